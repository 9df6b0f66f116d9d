# Makes the checkout importable when pytest runs without an installed package (pytest puts the
# directory of this rootdir conftest first on sys.path).

import os
import shutil

import pytest


@pytest.fixture
def valgrind() -> str:
    """The valgrind executable. Without it the test is skipped, except where valgrind is
    required (``PGA_CASADI_REQUIRE_VALGRIND=1``, as ``.ci/run`` sets): there it fails."""
    path = shutil.which("valgrind")
    if path is None:
        if os.environ.get("PGA_CASADI_REQUIRE_VALGRIND") == "1":
            pytest.fail("valgrind is not installed but PGA_CASADI_REQUIRE_VALGRIND=1 requires it")
        pytest.skip("valgrind is not installed")
    return path
