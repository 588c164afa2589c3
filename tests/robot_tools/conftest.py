"""What the tests of the robot-side tools share: the `salm` binary and one `salm serve` on 127.0.0.1
with a fresh SQLite file."""

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "support"))
from salm_binary import salm_binary, start_salm, stop_salm  # noqa: E402


@pytest.fixture(scope="session")
def server(tmp_path_factory):
    """The base URL of `salm serve`, running for the whole session."""
    binary = salm_binary(tmp_path_factory.mktemp("bin"))
    process, url = start_salm(binary, tmp_path_factory.mktemp("serve") / "salm.db")
    try:
        yield url
    finally:
        stop_salm(process)
