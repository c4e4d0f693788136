"""scripts/offline_residual_seeds.py: seeds side by side, / PID, / the reference, tie where intervals overlap."""

import json

import pytest

from tests.scripts import load_script

seeds = load_script("offline_residual_seeds")


def _write(path, **methods):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"methods": {m: {"mean_error": v} for m, v in methods.items()}}))


def test_rows_give_mean_std_ratios_and_tie_only_where_intervals_overlap(tmp_path):
    _write(tmp_path / "peers" / "closed_loop_plant1.json", pid=0.010, integrator=0.005)
    ref = tmp_path / "ref.json"
    _write(ref, **{"online[a]": 0.002, "online[b]": 0.004})  # 3.00 ± 1.00 mm
    for name, v in (("near", 0.0038), ("far0", 0.006), ("far1", 0.008)):
        _write(tmp_path / name / "closed_loop_plant1.json", online=v)
    out = tmp_path / "t.md"
    argv = [
        "--robot",
        "1",
        "--peers",
        str(tmp_path / "peers"),
        "--reference",
        "on",
        f"{ref}#online[a]",
        f"{ref}#online[b]",
        "--method",
        "near",
        str(tmp_path / "near"),
        "--method",
        "far",
        str(tmp_path / "far0"),
        str(tmp_path / "far1"),
        "--out",
        str(out),
    ]
    assert seeds.main(argv) == 0
    text = out.read_text()
    assert "| on | 2 | 3.00 ± 1.00 | 2.00, 4.00 | 0.300 ± 0.100 | - |" in text
    assert "| integrator | 1 | 5.00 ± 0.00 | 5.00 | 0.500 ± 0.000 | 1.67 |" in text  # 5 > 3 + 1: no tie
    assert "| near | 1 | 3.80 ± 0.00 | 3.80 | 0.380 ± 0.000 | 1.27 (tie) |" in text
    assert "| far | 2 | 7.00 ± 1.00 | 6.00, 8.00 | 0.700 ± 0.100 | 2.33 |" in text  # 6 > 4: no tie


def test_a_missing_method_is_one_error_naming_it(tmp_path):
    _write(tmp_path / "r" / "closed_loop_plant0.json", pid=0.01)
    with pytest.raises(SystemExit, match="no method 'online'"):
        seeds.main(["--peers", str(tmp_path / "r"), "--reference", "on", str(tmp_path / "r")])
