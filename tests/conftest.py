"""Fixtures shared by the test files."""

import signal
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# A shell without job control starts a background command (`make test &` in a script) with
# SIGINT ignored, and an ignored signal stays ignored in every process it starts: the tests
# that press Ctrl-C on a run would see it ignored, as rifi leaves it (cosim.signals). Python's
# own handler here is reset to the default action in each child at exec.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def fmus_built():
    """Build the FMUs once per session (build_all is idempotent: a no-op when up to date).
    A test file that runs FMUs says `pytestmark = pytest.mark.usefixtures("fmus_built")`."""
    import build_fmus
    build_fmus.build_all(log=lambda *a: None)


@pytest.fixture(scope="session")
def native_built():
    """The plants' compiled sub-step loops (plant/native), built if they are not (cached; ~90 s
    the first time). A machine without g++ fails here: `make` installs it, and a missing
    library would leave the native tests comparing the Python loop with itself."""
    from plant import native
    native.build()
    native._LIB.clear()     # a plant made before the build looked the library up as missing


@pytest.fixture(scope="session")
def native_law_built():
    """The compiled impedance law (controllers/native), built if it is not (cached; ~50 s the
    first time); as native_built, a machine that cannot build it fails here."""
    from controllers import native
    native.build()
    native._MODULE.clear()  # a controller made before the build looked the law up as missing
