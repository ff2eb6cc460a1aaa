"""Rerun recordings: read back with RrdReader and compared with the same rollout run unrecorded."""

import shutil
import subprocess
import sys
from collections import defaultdict

import numpy as np
import pytest
import rerun.chunk as rc

from avgm_arms import make_env
from avgm_arms.recording import record_episodes
from avgm_arms.rollout import make_policy, run_episodes

HZ = 50.0


def read_rrd(path):
    """entity path -> {"static": [record batches], "temporal": [record batches]}."""
    out = defaultdict(lambda: {"static": [], "temporal": []})
    for chunk in rc.RrdReader(str(path)).stream().to_chunks():
        out[chunk.entity_path]["static" if chunk.is_static else "temporal"].append(chunk.to_record_batch())
    return out


def column(batches, name):
    values = []
    for b in batches:
        if name in b.schema.names:
            values += b.column(name).to_pylist()
    return values


def unrecorded(episodes, seed=0):
    """Rewards, actions and substep counts of the same scripted rollout, without recording."""
    env = make_env("colift", n_arms=2)
    act = make_policy(env, "scripted")
    rewards, actions, substeps = [], [], []

    def on_step(a, r, infos, extras):
        rewards.append(r["arm_0"])
        actions.append(env.action_names[a["arm_0"]])
        substeps.append(len(env.last_substeps["states"]))

    list(run_episodes(env, act, episodes, seed=seed, on_step=on_step))
    return rewards, actions, substeps, env


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "colift.rrd"
    env = make_env("colift", n_arms=2)
    record_episodes(env, make_policy(env, "scripted"), path, episodes=2, seed=0, hz=HZ)
    return path, read_rrd(path)


def test_entity_paths(recording):
    _, data = recording
    paths = set(data)
    for expected in ["/world/payload", "/world/payload/drum", "/world/payload/handle_0", "/world/floor",
                     "/world/arm_0/gripper/pad", "/world/arm_1/carriage", "/world/target",
                     "/agents/arm_0/action", "/agents/arm_1/energy", "/agents/arm_0/sees",
                     "/team/reward", "/team/return", "/team/success", "/payload/lift", "/payload/tilt"]:
        assert expected in paths, expected


def test_every_geom_is_drawn_once_static(recording):
    _, data = recording
    env = make_env("colift", n_arms=2)
    m = env.physics.model
    shapes = [p for p, d in data.items() if p.startswith("/world/") and any(
        any(n.startswith(("Boxes3D", "Cylinders3D", "Ellipsoids3D", "Capsules3D")) for n in b.schema.names)
        for b in d["static"])]
    assert len(shapes) == m.ngeom
    drum = data["/world/payload/drum"]["static"]
    r = env.physics.spec.drum_radius
    assert column(drum, "Cylinders3D:radii")[0][0] == pytest.approx(r)


def test_one_pose_per_recorded_frame(recording):
    _, data = recording
    rewards, _, substeps, env = unrecorded(2)
    stride = int(round(1 / (HZ * env.cfg.timestep)))
    frames = 2 + sum(len(range(stride - 1, s, stride)) + (1 if (s - 1) % stride != stride - 1 else 0) for s in substeps)
    for body in ["/world/arm_0/turret", "/world/arm_0/carriage", "/world/arm_0/boom", "/world/arm_0/gripper",
                 "/world/arm_1/gripper", "/world/payload"]:
        assert len(column(data[body]["temporal"], "Transform3D:translation")) == frames, body


def test_actions_and_rewards_match_the_env(recording):
    _, data = recording
    rewards, actions, _, _ = unrecorded(2)
    logged_rewards = [v[0] for v in column(data["/team/reward"]["temporal"], "Scalars:scalars")]
    np.testing.assert_allclose(logged_rewards, rewards, rtol=1e-6)
    logged_actions = [v[0] for v in column(data["/agents/arm_0/action"]["temporal"], "TextLog:text")]
    assert logged_actions == actions
    assert set(logged_actions) <= {"idle", "reach", "grasp_lift", "release", "lower"}


def test_timelines(recording):
    _, data = recording
    names = set()
    for b in data["/team/reward"]["temporal"]:
        names |= set(b.schema.names)
    assert {"sim_time", "macro_step", "episode"} <= names
    episodes = column(data["/team/reward"]["temporal"], "episode")
    assert episodes == sorted(episodes) and set(episodes) == {0, 1}


def test_rrd_verify(recording):
    path, _ = recording
    rerun = shutil.which("rerun") or str(__import__("pathlib").Path(sys.executable).parent / "rerun")
    out = subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_interrupted_recording_is_complete(tmp_path):
    env = make_env("colift", n_arms=2)
    inner = make_policy(env, "random", seed=0)
    calls = {"n": 0}

    class Interrupted:
        def act(self, obs, infos):
            calls["n"] += 1
            if calls["n"] == 4:
                raise KeyboardInterrupt
            return inner.act(obs, infos)

    from avgm_arms.config import Interrupted as Stopped

    path = tmp_path / "cut.rrd"
    with pytest.raises(Stopped, match="episode"):
        record_episodes(env, Interrupted(), path, episodes=3)
    assert path.exists() and not (tmp_path / "cut.rrd.part").exists()
    data = read_rrd(path)
    assert len(column(data["/team/reward"]["temporal"], "Scalars:scalars")) == 3
    # cut short again over the complete file: that file stays, the new part goes beside it
    before = path.read_bytes()
    calls["n"] = 0
    with pytest.raises(Stopped, match="cut.interrupted.rrd"):
        record_episodes(env, Interrupted(), path, episodes=3)
    assert path.read_bytes() == before and (tmp_path / "cut.interrupted.rrd").is_file()


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "avgm_arms.cli", *args], capture_output=True, text=True)


@pytest.mark.parametrize("args,needle", [
    (["record", "missing.yaml", "--out", "/tmp/x.rrd"], "does not exist"),
    (["record", "configs/colift_2arms.yaml", "--out", "/nonexistent/dir/x.rrd"], "cannot write"),
    (["record", "configs/colift_2arms.yaml", "--out", "x.txt"], "must end in .rrd"),
])
def test_record_cli_errors(args, needle):
    out = _cli(*args)
    assert out.returncode == 2 and needle in out.stderr and "Traceback" not in out.stderr


def test_unreadable_run_dir(tmp_path):
    out = _cli("record", str(tmp_path), "--out", str(tmp_path / "x.rrd"))
    assert out.returncode == 2 and "config.yaml" in out.stderr and "Traceback" not in out.stderr


def test_grid_recording(tmp_path):
    env = make_env("grid_lift")
    path = tmp_path / "grid.rrd"
    rewards = []
    summaries = record_episodes(env, make_policy(env, "random", seed=3), path, episodes=1, seed=0)
    list(run_episodes(env, make_policy(env, "random", seed=3), 1, seed=0,
                      on_step=lambda a, r, i, e: rewards.append(r["agent_0"])))
    data = read_rrd(path)
    for expected in ["/grid/walls", "/grid/agents", "/grid/targets", "/agents/agent_0/action", "/team/reward"]:
        assert expected in data, expected
    assert len(column(data["/grid/agents"]["temporal"], "Points2D:positions")) == summaries[0]["steps"] + 1
    logged = [v[0] for v in column(data["/team/reward"]["temporal"], "Scalars:scalars")]
    np.testing.assert_allclose(logged, rewards)


def test_training_records_every_k_evaluations_without_changing_the_run(tmp_path):
    from avgm_arms.train import train

    common = ["env_steps=400", "train.eval_interval=100", "train.progress=false", "algo=qmix"]
    train("configs/matrix.yaml", common + ["train.record_every=2"], out=tmp_path / "on")
    train("configs/matrix.yaml", common, out=tmp_path / "off")
    recordings = sorted((tmp_path / "on" / "recordings").glob("*.rrd"))
    assert [p.name for p in recordings] == ["eval_000000200.rrd", "eval_000000400.rrd"]
    assert not (tmp_path / "off" / "recordings").exists()
    assert "/team/reward" in read_rrd(recordings[-1])

    def metrics(d):  # everything but the wall-clock column
        import csv
        rows = list(csv.DictReader((tmp_path / d / "metrics.csv").open()))
        return [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]

    assert metrics("on") == metrics("off")


@pytest.mark.parametrize("algo,keys", [("avgm", ("q_p", "phi", "z")), ("qmix", ("q",))])
def test_recording_a_run_shows_its_credit_assignment(tmp_path, algo, keys):
    from avgm_arms.train import train

    run = tmp_path / "run"
    train("configs/colift_2arms.yaml", [f"algo={algo}", "env_steps=60", "train.n_envs=2",
                                         "train.learning_starts=2", "train.batch_size=2",
                                         "train.eval_episodes=1", "train.progress=false"], out=run)
    out = _cli("record", str(run), "--episodes", "1", "--out", str(tmp_path / "run.rrd"))
    assert out.returncode == 0, out.stderr
    data = read_rrd(tmp_path / "run.rrd")
    for key in keys:
        assert f"/agents/arm_0/{key}" in data, key
    env = make_env("colift", n_arms=2)
    actions = [v[0] for v in column(data["/agents/arm_1/action"]["temporal"], "TextLog:text")]
    greedy = column(data[f"/agents/arm_1/{keys[0]}"]["temporal"], "Scalars:scalars")
    assert [env.action_names[int(np.argmax(q))] for q in greedy] == actions  # acting is greedy on Q_p
    if algo == "avgm":
        phi = column(data["/agents/arm_1/phi"]["temporal"], "Scalars:scalars")
        assert all(len(p) == len(env.action_names) for p in phi)
        assert all(0 <= z[0] < 32 for z in column(data["/agents/arm_1/z"]["temporal"], "Scalars:scalars"))
