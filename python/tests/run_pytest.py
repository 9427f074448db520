"""Runs the Python module's pytest suite for ctest (python/CMakeLists.txt): exit 77, which
ctest reports as skipped, with one line saying why when pytest or numpy is missing."""
import sys

try:
    import numpy  # noqa: F401
    import pytest
except ImportError as e:
    print(f"python module tests skipped: {e.name} is not installed for {sys.executable} "
          "(Debian: apt-get install python3-pytest python3-numpy)")
    sys.exit(77)

sys.exit(pytest.main(["-q", "-p", "no:cacheprovider", *sys.argv[1:]]))
