"""scripts/data_driven_robots.py: the pooled table over runs and robots (from evaluation JSONs it finds)."""

import json

from tests.scripts import load_script

robots = load_script("data_driven_robots")


def _result(pid, online):
    return {"methods": {"pid": {"mean_error": pid}, "online": {"mean_error": online}}}


def test_the_table_pools_runs_per_robot_and_reads_existing_evaluations(tmp_path):
    runs = []
    for i, (pid, online) in enumerate([(0.010, 0.002), (0.010, 0.004)]):
        run = tmp_path / f"run{i}"
        run.mkdir()
        (run / "closed_loop_plant1.json").write_text(json.dumps(_result(pid, online)))
        runs.append(run)
    out = tmp_path / "t.md"
    assert robots.main([str(r) for r in runs] + ["--robots", "1", "--out", str(out)]) == 0
    text = out.read_text()
    assert "| 1 | online | 3.00 ± 1.00 | 0.300 ± 0.100 | 2 |" in text
    assert "| 1 | pid | 10.00 ± 0.00 | 1.000 ± 0.000 | 2 |" in text
