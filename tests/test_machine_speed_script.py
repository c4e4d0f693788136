"""scripts/diagnostics/machine_speed.py: the machine's reference rate is measured and printed; bad input refused."""

import pytest

from tests.scripts import load_script


def test_machine_speed_prints_a_positive_rate(capsys):
    speed = load_script("diagnostics/machine_speed")
    assert speed.cartpole_rate(200) > 0
    speed.main(["--steps", "50"])
    rate = capsys.readouterr().out.rsplit(": ", 1)[1]
    assert float(rate.replace(",", "")) > 0
    with pytest.raises(SystemExit):
        speed.main(["--steps", "0"])
