import pytest
import warp as wp

wp.config.log_level = 40  # warnings and errors only; the init banner is noise in test logs


@pytest.fixture(scope="session")
def device():
    wp.init()
    return "cpu"
