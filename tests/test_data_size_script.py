"""scripts/data_driven_data_size.py: its arguments are checked against the database before any training."""

import pytest

from tests.scripts import load_script
from tests.tiny import tiny_pid_database


@pytest.fixture(scope="module")
def two_row_db(tmp_path_factory):
    return tiny_pid_database(tmp_path_factory.mktemp("db") / "db", n_trajectories=1)  # the circle + 1 row


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--sizes", "1", "4"], "--sizes must lie in [1, 2]"),
        (["--sizes", "0", "1"], "--sizes must lie in [1, 2]"),
        (["--sizes", "1", "--jobs", "0"], "--jobs must be an integer >= 1, got 0"),
        (["--sizes", "1", "--train-seeds", "0", "0"], "--train-seeds must be distinct integers >= 0"),
        (["--sizes", "1", "--train-seeds", "-1"], "--train-seeds must be distinct integers >= 0"),
    ],
)
def test_bad_sizes_or_jobs_fail_before_training(two_row_db, tmp_path, argv, message):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        load_script("data_driven_data_size").main([str(two_row_db), str(out), *argv])
    assert message in str(exc.value)
    assert not out.exists()  # nothing trained, nothing written
