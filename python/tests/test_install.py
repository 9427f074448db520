"""`cmake --install` puts the module in the Python directory under the prefix, where a
fresh interpreter imports it and runs a calibration."""
import os
import subprocess
import sys

import pytest


def test_installed_module_imports_from_the_prefix(tmp_path):
    build = os.environ.get("ENDOCP_BUILD_DIR")
    rel = os.environ.get("ENDOCP_PYTHON_INSTALL_DIR")
    if not build or not rel:
        pytest.skip("run from ctest (ENDOCP_BUILD_DIR, ENDOCP_PYTHON_INSTALL_DIR)")
    cmake = os.environ.get("ENDOCP_CMAKE", "cmake")
    prefix = tmp_path / "prefix"
    r = subprocess.run([cmake, "--install", build, "--component", "python", "--prefix", prefix],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    site = prefix / rel
    installed = [n for n in os.listdir(site) if n.startswith("endocp") and n.endswith(".so")]
    assert len(installed) == 1, os.listdir(site)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(site)
    script = ("import endocp, numpy as np; print(endocp.__file__); "
              "print(endocp.calibrate(np.arange(99.0).reshape(99, 1, 1), 0.5, 0.5)['q'][0, 0])")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env,
                       cwd=tmp_path)  # not the build directory, which holds a module too
    assert r.returncode == 0, r.stderr
    where, q = r.stdout.split()
    assert where == str(site / installed[0])
    # K = 99, eps = delta = 0.5: Beta^-1_{100-v,v}(0.5) >= 0.5 holds up to v = 50 (the
    # median of Beta(50, 50) is 0.5), so p = 50 and q is the 50th smallest of 0..98.
    assert float(q) == 49.0
