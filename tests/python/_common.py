"""Helpers shared by the Python peers of the system tests (imported from the
script's own directory, which Python puts first on sys.path)."""
import importlib
import subprocess
import sys

# The reference implementation the compatibility scripts compare against.
SPINNAKER_PACKAGES = ["spinnman==1!7.4.1", "spinnfrontendcommon==1!7.4.1"]


def ensure_reference(probe, name):
    """Import `probe`, pip-installing the sPyNNaker reference packages if it is
    missing; False (after printing SKIP) only when pip itself is unavailable."""
    try:
        importlib.import_module(probe)
        return True
    except ImportError:
        pass
    try:
        import pip  # noqa: F401
    except ImportError:
        print(f"SKIP: {name} is not installed and pip is unavailable")
        return False
    subprocess.check_call([sys.executable, "-m", "pip", "install", "-q",
                           "--disable-pip-version-check", *SPINNAKER_PACKAGES])
    return True
