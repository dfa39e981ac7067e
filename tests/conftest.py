import os

import pytest
import warp as wp

os.environ.setdefault("WARP_PCISPH_TEST", "1")
wp.config.log_level = 40  # warnings and errors only; the init banner is noise in test logs


@pytest.fixture(scope="session")
def device():
    wp.init()
    return "cpu"
