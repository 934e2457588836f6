"""The rifi command line (cosim/cli.py): commands, exit status, nothing written on bad input."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cosim.cli import EXTENSIONS, main  # noqa: E402

SCEN = ROOT / "scenarios"
SINGLE = str(SCEN / "single_arm_step.toml")


pytestmark = pytest.mark.usefixtures("fmus_built")   # tests/conftest.py


def _status(path):
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}["run"]["status"]


def test_run_completed_exit_0(tmp_path, capsys):
    out = tmp_path / "run.mcap"
    assert main(["run", SINGLE, "-o", str(out), "--set", "stop_time=0.2"]) == 0
    assert _status(out) == "completed"
    text = capsys.readouterr().out
    assert "completed" in text and "real time" in text


def test_run_diverged_exit_1(tmp_path):
    out = tmp_path / "run.mcap"
    rc = main(["run", SINGLE, "-o", str(out), "--quiet", "--set", "arm1.kappa=0.3"])
    assert rc == 1
    assert _status(out) == "diverged"


@pytest.mark.parametrize("sets", [
    ["arm1.nope=1"],                       # unknown variable
    ["arm1.kappa=fast"],                   # wrong type
    ["arm1.kappa"],                        # no value
    ["step_size=0.01", "stop_time=0.1"],   # differs from the controllers' sample period
    ["plant.contact_stiffness=-1"],        # the FMU refuses it at initialisation
])
def test_bad_input_exit_2_writes_nothing(tmp_path, capsys, sets):
    out = tmp_path / "run.mcap"
    argv = ["run", SINGLE, "-o", str(out), "--quiet"]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 2
    assert not out.exists()
    assert capsys.readouterr().err.startswith("rifi run: ")


def test_missing_scenario_exit_2(tmp_path):
    assert main(["run", str(tmp_path / "nope.toml"), "-o", str(tmp_path / "x.mcap")]) == 2
    assert not (tmp_path / "x.mcap").exists()


def test_algebraic_loop_exit_2(tmp_path, capsys):
    p = tmp_path / "loop.toml"
    p.write_text("""
step_size = 0.005
stop_time = 0.05
[instances.a]
fmu = "CommsDelay"
[instances.b]
fmu = "CommsDelay"
[[connections]]
from = "a.y[1]"
to = "b.u[1]"
[[connections]]
from = "b.y[1]"
to = "a.u[1]"
""")
    assert main(["run", str(p), "-o", str(tmp_path / "x.mcap")]) == 2
    assert "algebraic loop" in capsys.readouterr().err
    assert not (tmp_path / "x.mcap").exists()


def test_theory_json(capsys):
    assert main(["theory", SINGLE, "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["theorem"] == 1 and rec["extra_delay"] == 0
    assert rec["kappa_bound"] == pytest.approx(0.5)
    # kappa form: Phi_cl = (1 - 1/kappa) I (eq. 28)
    assert all(abs(re - 0.5) < 1e-9 and abs(im) < 1e-9 for re, im in rec["Phi_eigenvalues"])
    assert main(["theory", SINGLE, "--json", "--set", "algorithm=jacobi"]) == 0
    assert json.loads(capsys.readouterr().out)["kappa_bound"] == pytest.approx(1.0)
    assert main(["theory", str(SCEN / "single_arm_step_delay.toml"), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["extra_delay"] == 1 and rec["kappa_bound"] == pytest.approx(1.0)


def test_theory_text_dual(capsys):
    assert main(["theory", str(SCEN / "dual_arm_step.toml")]) == 0
    text = capsys.readouterr().out
    assert "Theorem 2" in text and "kappa* = 0.5000" in text


def test_extension_subcommands_are_listed(capsys):
    for name in EXTENSIONS:
        with pytest.raises(SystemExit):
            main([name, "--help"])
    capsys.readouterr()


def test_console_entry_exit_status(tmp_path):
    """The real process exit status (python -m cosim.cli is what `rifi` runs)."""
    out = tmp_path / "x.mcap"
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", SINGLE, "-o", str(out),
                        "--quiet", "--set", "arm1.nope=1"], cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    assert not out.exists()


def test_theory_unavailable_is_recorded_not_raised(monkeypatch):
    """Without cosim.theory.predict (controllers/ missing), runs record why in the theory record."""
    import cosim.cli as cli
    monkeypatch.setitem(sys.modules, "cosim.theory.predict", None)   # the import then fails
    theory = cli._theory_fn()
    got = theory(None)
    assert got.available is False and got.reason.startswith("cosim.theory.predict: ")
