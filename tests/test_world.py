"""The world model: outlier-robust fusion, genuine moves, staleness on the clock, reachability."""

from __future__ import annotations

import math

import numpy as np
import pytest

from arrc_bt.config import Workspace, load_config
from arrc_bt.perception import Observation
from arrc_bt.ports import ManualClock
from arrc_bt.world import WorldModel, WorldOptions, angle_diff_deg, circular_mean_deg


def obs(label="screwdriver", xyz=(400.0, 50.0, 70.0), yaw=30.0, conf=0.9, stamp=0.0, tag_id=3):
    return Observation(tag_id=tag_id, label=label, bbox=(0, 0, 10, 10), position_mm=tuple(float(v) for v in xyz),
                       yaw_deg=yaw, confidence=conf, stamp=stamp, pixel_size=40.0, depth_spread_mm=0.5,
                       source="depth", consistent=True, hamming=0, decision_margin=100.0)


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture
def world(config):
    return WorldModel.from_config(config)


def noisy_stream(rng, centre, n, t0=0.0, dt=0.1, sigma=0.5, **kw):
    return [obs(xyz=np.asarray(centre) + rng.normal(0, sigma, 3), stamp=t0 + i * dt, **kw) for i in range(n)]


def test_first_observation_is_known_and_usable(world):
    assert world.get("screwdriver", 0.0) is None and world.is_stale("screwdriver", 0.0)
    (r,) = world.update(obs())
    assert r.outcome == "new"
    est = world.get("screwdriver", 0.5)
    assert est is not None and est.usable
    assert est.position_mm == pytest.approx((400, 50, 70))
    assert est.yaw_deg == pytest.approx(30.0) and est.n_obs == 1


def test_one_outlier_frame_cannot_move_an_object(world):
    rng = np.random.default_rng(0)
    world.update(noisy_stream(rng, (400, 50, 70), 5))
    before = world.get("screwdriver", 0.5).position
    (r,) = world.update(obs(xyz=(440, 20, 70), stamp=0.6))          # 5 cm off: a wrong depth patch
    assert r.outcome == "candidate"
    est = world.estimate("screwdriver", 0.7)
    assert np.linalg.norm(est.position - before) < 1e-9              # not moved ...
    assert est.disputed and est.pending == 1 and est.pending_mm == pytest.approx(50, abs=2)
    assert "re-observe" in est.reason
    assert world.get("screwdriver", 0.7) is None                     # ... but not acted on either
    world.update(noisy_stream(rng, (400, 50, 70), 1, t0=0.7))       # back to normal: doubt cleared
    assert world.stats("screwdriver")["pending"] == 0
    assert np.linalg.norm(world.get("screwdriver", 1.0).position - (400, 50, 70)) < 1.0


def test_alternating_outliers_never_move_the_estimate(world):
    rng = np.random.default_rng(1)
    world.update(noisy_stream(rng, (420, -30, 65), 3))
    for i in range(10):
        far = (420 + 60 * math.cos(i), -30 + 60 * math.sin(i), 65)
        world.update([obs(xyz=far, stamp=1 + i * 0.2), *noisy_stream(rng, (420, -30, 65), 1, t0=1.1 + i * 0.2)])
        assert np.linalg.norm(world.get("screwdriver", 3.0).position - (420, -30, 65)) < 1.0


def test_a_genuine_move_is_accepted_after_consistent_evidence(world):
    rng = np.random.default_rng(2)
    world.update(noisy_stream(rng, (400, 50, 70), 4))
    results = world.update(noisy_stream(rng, (480, 120, 70), 3, t0=1.0))
    assert [r.outcome for r in results] == ["candidate", "candidate", "moved"]
    assert np.linalg.norm(world.get("screwdriver", 1.3).position - (480, 120, 70)) < 1.5


def test_inconsistent_candidates_do_not_make_a_move(world):
    world.update(obs(xyz=(400, 50, 70)))
    outs = world.update([obs(xyz=(460, 50, 70), stamp=1), obs(xyz=(400, 120, 70), stamp=2),
                         obs(xyz=(340, 50, 70), stamp=3)])
    assert {r.outcome for r in outs} == {"candidate"}
    assert world.estimate("screwdriver", 3).position_mm == pytest.approx((400, 50, 70))


def test_yaw_outliers_are_gated_and_yaw_wraps(world):
    world.update([obs(yaw=179.0, stamp=0), obs(yaw=-179.0, stamp=0.1), obs(yaw=178.5, stamp=0.2)])
    assert abs(angle_diff_deg(world.get("screwdriver", 0.3).yaw_deg, 179.5)) < 1.0
    (r,) = world.update(obs(yaw=90.0, stamp=0.4))
    assert r.outcome == "candidate"
    assert circular_mean_deg([350.0, 10.0]) == pytest.approx(0.0, abs=1e-9)


def test_low_confidence_observations_are_not_fused(world):
    world.update(obs())
    (r,) = world.update(obs(xyz=(402, 50, 70), conf=0.1, stamp=1.0))
    assert r.outcome == "ignored" and "confidence" in r.detail
    assert world.get("screwdriver", 1.0).last_seen == 0.0
    assert world.update(obs(label="cup", conf=0.05))[0].outcome == "ignored"
    assert world.estimate("cup", 0.0) is None


def test_staleness_follows_the_clock(world):
    clock = ManualClock()
    world.update(obs(stamp=clock.now()))
    clock.advance(5.0)
    assert not world.is_stale("screwdriver", clock.now(), max_age_s=6.0)
    clock.advance(2.0)
    assert world.is_stale("screwdriver", clock.now(), max_age_s=6.0)
    assert world.get("screwdriver", clock.now(), max_age_s=6.0) is None
    est = world.estimate("screwdriver", clock.now(), max_age_s=6.0)
    assert est.stale and "last seen 7.0 s ago" in est.reason
    (row,) = world.summary(clock.now(), max_age_s=6.0)
    assert row["stale"] is True and row["age_s"] == pytest.approx(7.0)
    # The default threshold comes from the options.
    assert world.is_stale("screwdriver", clock.now() + world.options.max_age_s) is True


def test_positions_outside_the_workspace_are_flagged_not_used(world, config):
    ws = config.robot.limits.workspace_mm
    below = world.options.max_below_floor_mm
    world.update([obs(label="far", xyz=(ws.x[1] + 40, 0, 70)), obs(label="sunk", xyz=(400, 0, ws.z[0] - below - 5)),
                  obs(label="ok_low", xyz=(400, 0, ws.z[0] - 5)), obs(label="high", xyz=(400, 0, ws.z[1] + 100))])
    rows = {r["label"]: r for r in world.summary(0.0)}
    assert rows["far"]["reachable"] is False and "outside the workspace x" in rows["far"]["reason"]
    assert rows["sunk"]["reachable"] is False and "under the TCP floor" in rows["sunk"]["reason"]
    assert rows["high"]["reachable"] is False and "above the workspace" in rows["high"]["reason"]
    # The box bounds the TCP, not the object: a tray floor 5 mm under z_min is still reachable.
    assert rows["ok_low"]["reachable"] is True
    assert world.get("far", 0.0) is None and world.get("ok_low", 0.0) is not None


def test_reachability_includes_an_ik_solution():
    huge = Workspace(x=(-3000.0, 3000.0), y=(-3000.0, 3000.0), z=(0.0, 3000.0))
    w = WorldModel(huge, WorldOptions(), tcp_offset_mm=(0, 0, 172), ik_seed=np.radians([0, 20, -35, 0, -55, 0]))
    assert w.reachable((450, 0, 80))[0]
    ok, why = w.reachable((1500, 0, 80))
    assert not ok and "no IK solution" in why
    assert WorldModel(huge, WorldOptions(check_ik=False)).reachable((1500, 0, 80)) == (True, None)


def test_out_of_order_and_forget(world):
    world.update(obs(stamp=2.0))
    assert world.update(obs(stamp=1.0, xyz=(401, 50, 70)))[0].outcome == "ignored"
    world.forget("screwdriver")
    assert world.estimate("screwdriver", 2.0) is None
    assert world.update(obs(stamp=3.0, xyz=(500, 0, 70)))[0].outcome == "new"


def test_summary_is_the_planner_view(world):
    world.update([obs(label="cup", xyz=(450.0, -120.0, 90.0), yaw=-10.0), obs(label="screwdriver")])
    rows = world.summary(1.0)
    assert [r["label"] for r in rows] == ["cup", "screwdriver"]
    assert set(rows[0]) >= {"label", "position_mm", "yaw_deg", "confidence", "age_s", "stale", "reachable"}
    assert rows[0]["position_mm"] == [450.0, -120.0, 90.0] and rows[0]["age_s"] == 1.0


def test_options_are_checked_where_used_and_load_from_yaml(tmp_path, config):
    from arrc_bt.config import ConfigError, load_dataclass

    with pytest.raises(ValueError, match="window: must be >= 1"):
        WorldModel(config.robot.limits.workspace_mm, WorldOptions(window=0))
    f = tmp_path / "world.yaml"
    f.write_text("gate_mm: 8.0\nwindow: 0\nmin_confidence: 2\n")
    with pytest.raises(ConfigError) as err:
        load_dataclass(WorldOptions, f)
    assert "window" in str(err.value) and "min_confidence" in str(err.value)
    f.write_text("gate_mm: 8.0\nmax_age_s: 4\n")
    assert load_dataclass(WorldOptions, f) == WorldOptions(gate_mm=8.0, max_age_s=4.0)


def test_from_config_takes_the_world_section_of_perception_yaml(tmp_path):
    import shutil

    import yaml

    from arrc_bt.config import DEFAULT_CONFIG_DIR

    shutil.copytree(DEFAULT_CONFIG_DIR, tmp_path / "config")
    f = tmp_path / "config" / "perception.yaml"
    data = yaml.safe_load(f.read_text())
    data["world"].update(gate_mm=5.0, max_age_s=2.0)
    f.write_text(yaml.safe_dump(data))
    cfg = load_config(tmp_path / "config")
    w = WorldModel.from_config(cfg)
    assert w.options == cfg.world and (w.options.gate_mm, w.options.max_age_s) == (5.0, 2.0)
    w.update(obs(xyz=(400, 50, 70), stamp=0.0))
    assert w.update(obs(xyz=(400, 57, 70), stamp=0.1))[0].outcome == "candidate"     # 7 mm: over the 5 mm gate
    assert w.get("screwdriver", 2.5) is None and w.estimate("screwdriver", 2.5).stale
    assert WorldModel.from_config(cfg, WorldOptions(max_age_s=1.0)).options.max_age_s == 1.0

