"""Backends behind one factory: the table, its errors, the Cell contract, and the sim backend as one Cell."""

from __future__ import annotations

import sys
import textwrap

import pytest

from arrc_bt import backends
from arrc_bt.backends import Backend, BackendError, check_rate, get_backend, make_cell
from arrc_bt.compiler import compile_plan
from arrc_bt.config import load_config
from arrc_bt.context import TaskContext
from arrc_bt.plan import validate
from arrc_bt.ports import Cell, GroundTruth, ManualClock, PortCell
from arrc_bt.runner import Runner
from scripted import ScriptedFactory

CFG = load_config()


@pytest.fixture
def toy_backend(tmp_path, monkeypatch):
    """A backend of our own, added to the table the way the real cell will be: one module, one row."""
    (tmp_path / "toy_cell_backend.py").write_text(textwrap.dedent("""
        from arrc_bt.ports import ManualClock, PortCell

        def make_toy_cell(config, speed=1.0):
            clock = ManualClock()
            return PortCell(None, None, None, clock, lambda dt: clock.advance(dt * speed), backend="toy",
                            hardware=False)

        def make_not_a_cell(config):
            return object()
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(backends.BACKENDS, "toy", Backend("toy", "toy_cell_backend", "make_toy_cell", "a toy"))
    yield
    sys.modules.pop("toy_cell_backend", None)


def test_an_unknown_backend_names_every_known_one():
    with pytest.raises(BackendError) as err:
        make_cell(CFG, "moon")
    assert "unknown backend 'moon'" in str(err.value)
    for name in backends.BACKENDS:
        assert name in str(err.value)


def test_a_new_backend_is_one_table_row(toy_backend):
    cell = make_cell(CFG, "toy", speed=2.0)
    assert isinstance(cell, Cell) and cell.backend == "toy" and not cell.is_hardware
    cell.advance(0.5)
    assert cell.clock.now() == pytest.approx(1.0)
    assert cell.ground_truth is None


def test_options_a_backend_does_not_take_are_refused_before_it_is_built(toy_backend):
    with pytest.raises(BackendError, match=r"'toy'.*colour"):
        make_cell(CFG, "toy", colour="red")


def test_a_factory_must_return_a_cell(toy_backend, monkeypatch):
    monkeypatch.setitem(backends.BACKENDS, "bad", Backend("bad", "toy_cell_backend", "make_not_a_cell", "broken"))
    with pytest.raises(BackendError, match=r"not an arrc_bt\.ports\.Cell"):
        make_cell(CFG, "bad")


def test_a_backend_must_not_lie_about_being_hardware(toy_backend, monkeypatch):
    """The caps-off ablation is refused on hardware by ``is_hardware``: a row and its cell must agree."""
    monkeypatch.setitem(backends.BACKENDS, "arm", Backend("arm", "toy_cell_backend", "make_toy_cell", "a real arm",
                                                          hardware=True))
    with pytest.raises(BackendError, match=r"'arm' is declared hardware but its cell says is_hardware=False"):
        make_cell(CFG, "arm")


def test_a_backend_whose_packages_are_missing_says_what_it_needs(monkeypatch):
    monkeypatch.setitem(backends.BACKENDS, "xarm", Backend("xarm", "no_such_xarm_adapter_module", "make", "the arm",
                                                           hardware=True, needs=("xarm-python-sdk",)))
    with pytest.raises(BackendError, match=r"cannot load on this machine \(it needs xarm-python-sdk\)"):
        make_cell(CFG, "xarm")


def test_the_rate_check_uses_the_backends_physics_rate():
    from arrc_bt.sim.ports import PHYSICS_HZ

    assert get_backend("sim").physics_hz == PHYSICS_HZ
    assert check_rate("sim", 60.0) is None and check_rate("sim", 240.0) is None
    problem = check_rate("sim", 50.0)
    assert problem is not None and "240 Hz" in problem and "60" in problem
    assert check_rate("sim", 480.0) is not None and check_rate("sim", 0.0) is not None


def test_the_rate_check_reads_the_configured_physics_rate(tmp_path):
    """The twin steps at ``physics.yaml``'s rate (120 Hz shipped): 80 Hz divides 240 but not 120, and 240 Hz
    control would need two ticks per physics step."""
    from arrc_bt.config import load_config

    root = load_config().root
    assert check_rate("sim", 60.0, root) is None
    problem = check_rate("sim", 80.0, root)
    assert problem is not None and "120 Hz" in problem
    assert check_rate("sim", 240.0, root) is not None
    (tmp_path / "physics.yaml").write_text("rate_hz: 240\n", encoding="utf-8")
    assert check_rate("sim", 80.0, tmp_path) is None


def test_cell_is_an_abstract_base_every_backend_implements():
    with pytest.raises(TypeError, match="abstract"):
        Cell(None, None, None, ManualClock())  # type: ignore[abstract]
    closed = []
    with PortCell(None, None, None, ManualClock(), lambda dt: None, backend="xarm", close=lambda: closed.append(1)) \
            as cell:
        assert cell.is_hardware            # anything but the simulator is assumed to move a real arm
    assert closed == [1]


def test_observers_watch_every_tick_in_order():
    clock = ManualClock()
    ctx = TaskContext.create(clock)
    plan = validate({"goal": "t", "steps": [{"action": "WAIT", "params": {"duration_sec": 1}}]}, CFG)
    task = compile_plan(plan, CFG, ScriptedFactory(default=(3, "SUCCESS")), ctx, replanner=None, max_replans=0)
    seen: list[tuple[str, int]] = []
    runner = Runner(task, clock.advance, 0.1, observers=[lambda r: seen.append(("a", r.tick_count)),
                                                         lambda r: seen.append(("b", r.tick_count))])
    result = runner.run(max_ticks=50)
    assert result.status == "SUCCESS"
    assert seen == [(name, tick) for tick in range(1, result.ticks + 1) for name in ("a", "b")]


@pytest.mark.sim
def test_the_sim_backend_is_a_cell_with_typed_handles_and_nothing_patched_on():
    from arrc_bt.sim.cell import SimCell, SimHandles

    with make_cell(CFG, "sim", scene="default", renderer="tiny") as cell:
        assert isinstance(cell, SimCell) and cell.backend == "sim" and not cell.is_hardware
        assert isinstance(cell.handles, SimHandles) and cell.handles.layout.name == "default"
        assert isinstance(cell.ground_truth, GroundTruth)
        assert "screwdriver" in cell.ground_truth.labels()
        assert set(vars(cell)) == {"arm", "gripper", "camera", "clock", "handles", "_truth", "_closed"}
        t0 = cell.clock.now()
        cell.advance(1 / 60)
        assert cell.clock.now() == pytest.approx(t0 + 1 / 60)
    cell.close()                                   # closing twice is harmless


@pytest.mark.sim
def test_the_sim_backend_refuses_an_option_it_does_not_take():
    with pytest.raises(BackendError, match=r"'sim'.*speed"):
        make_cell(CFG, "sim", speed=2.0)
