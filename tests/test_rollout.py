"""The episode runner: one loop for every rollout, its policy adapters, pixel modes and workers."""

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from spies import PixelSpy

from dpl_aug_env._jsonio import json_ready
from dpl_aug_env._registration import DEFAULT_ENV_ID, V0_ENV_ID
from dpl_aug_env.policies.factory import make_policy
from dpl_aug_env.rollout import (
    EpisodeObserver,
    episode_step_limit,
    policy_actor,
    run_episode,
    shuffled_seed,
)

BASELINE = json.loads((Path(__file__).parent / "data" / "rollout_baseline.json").read_text())
"""Per-episode results on v0 recorded with the loops as they were before the runner (same seeds).

What it guards: **unchanged behaviour through refactors** (the runner, the evaluation, Table I's
loop, the wrapper, the MPC's code path give the figures they gave before). What it does not
guard: **correctness**. Its values were recorded from the code itself, and recorded again more
than once; a fault present when they were recorded is in them. Correctness is checked
independently by :data:`INDEPENDENT_CHECKS` (the MPC against a sparse QP written apart from the
condensed one, the MPC smoother than linear interpolation on a swing), which
``test_the_independent_checks_sit_beside_the_baseline`` keeps in the suite.

``table1_expert``'s ``mpc 2x`` row depends on the CPU's BLAS; it was recorded again with the
kernels the suite pins (``tests/conftest.py``), the other demonstrator rows are the first
recording, and they hold on the Intel Xeon and the AMD EPYC tried. ``sarnn_open_loop`` holds the
packaged v0 SARNN's joint targets on the demonstrator's frames, recorded on the AMD EPYC with the
suite's pins as ``sarnn_on_the_demonstrators_frames().tolist()``.
A closed-loop SARNN episode is not recorded: with the same pins it ended at 16.6 s on an Intel
Xeon and at 16.5 s on an AMD EPYC, so its outcome is checked on one machine only (one worker
against two, success).
"""
INDEPENDENT_CHECKS = {
    "test_smoothing_mpc.py": (
        "test_condensed_qp_matches_sparse_qp",
        "test_terminal_braking_matches_sparse_qp_with_the_same_rows",
    ),
    "test_table1.py": ("test_mpc_is_smoother_than_linear_on_a_swing",),
}
"""The tests that check what :data:`BASELINE` cannot: that the recorded behaviour is right."""
SARNN_OPEN_LOOP_STEPS = 60
"""Steps of the demonstrator's episode the SARNN watches in the open-loop check (6 s at 10 Hz)."""
SARNN_OPEN_LOOP_TOLERANCE = 1e-4
"""[rad, gripper m]: what CPU kernels and the renderer may move a watched joint target by.

The recorded targets were made on an AMD EPYC; a wrong normalisation, checkpoint or recurrent
state moves them by far more than this.
"""
TIMING_KEYS = {"tick_time_median_s", "tick_time_p99_s"}
"""Wall-clock figures: they differ from run to run."""


@pytest.fixture(scope="module")
def state_env():
    env = gym.make(DEFAULT_ENV_ID, obs_mode="state")
    yield env
    env.close()


class Counting(EpisodeObserver):
    """Counts the resets and notes the step numbers it sees."""

    def __init__(self):
        self.resets, self.steps = 0, []

    def on_reset(self, env, obs, info):
        """Count the reset."""
        self.resets += 1

    def on_step(self, env, transition):
        """Note the step."""
        self.steps.append(transition.step)


def test_the_runner_calls_observers_and_honours_limits_and_stop(state_env):
    policy = make_policy("expert", state_env, seed=3)
    seen = Counting()
    outcome = run_episode(state_env, policy, 3, max_steps=4, observers=[seen])
    assert (seen.resets, seen.steps) == (1, [1, 2, 3, 4])
    assert outcome.steps == 4 and not outcome.success and math.isnan(outcome.task_time_s)
    assert not outcome.terminated and not outcome.truncated
    np.testing.assert_allclose(outcome.final_time_s, 0.4, atol=1e-9)  # 4 steps of 100 ms
    stopped = run_episode(state_env, policy, 3, max_steps=10, stop=lambda t: t.step == 2)
    assert stopped.steps == 2


def test_the_same_seed_gives_the_same_episode(state_env):
    def run():
        actions = []

        class Keep(EpisodeObserver):
            def on_step(self, env, transition):
                actions.append(transition.next_obs["agent_pos"].copy())

        run_episode(state_env, make_policy("expert", state_env, seed=1), 1, max_steps=6,
                    observers=[Keep()])  # fmt: skip
        return np.stack(actions)

    np.testing.assert_array_equal(run(), run())


def test_step_limit_comes_from_the_spec_or_must_be_given(state_env):
    assert episode_step_limit(state_env) == 600  # v1's registered limit
    assert episode_step_limit(state_env, 7) == 7
    with pytest.raises(ValueError, match="max_steps"):
        episode_step_limit(state_env.unwrapped)
    with pytest.raises(ValueError, match="max_steps"):
        episode_step_limit(state_env, 0)


def test_policy_adapters():
    obs = {"agent_pos": np.zeros(9)}

    class Acts:
        def act(self, obs):
            return np.ones(9)

    class Predicts:
        def predict(self, obs, deterministic=False):
            assert deterministic
            return np.full(9, 2.0), None

    class Previews:
        def __init__(self):
            self.advanced = 0

        def reference(self, obs, horizon, advance=False):
            self.advanced += advance
            return np.arange(horizon * 9, dtype=np.float64).reshape(horizon, 9)

    assert policy_actor(Acts())(obs).tolist() == [1.0] * 9
    assert policy_actor(Predicts())(obs).tolist() == [2.0] * 9
    assert policy_actor(lambda o: np.full(9, 3.0))(obs).dtype == np.float32
    previews = Previews()
    chunk = policy_actor(previews, preview=3)(obs)
    assert chunk.shape == (3, 9) and chunk.dtype == np.float32 and previews.advanced == 1
    with pytest.raises(ValueError, match="reference"):
        policy_actor(Acts(), preview=2)
    with pytest.raises(ValueError, match="act"):
        policy_actor(object())


def test_make_policy_errors():
    with pytest.raises(ValueError, match="known policies: expert, expert-clean, sarnn"):
        make_policy("nope", None)
    with pytest.raises(ValueError, match="no checkpoint"):
        make_policy("expert", None, checkpoint="x.pt")


@pytest.mark.slow
def test_pixel_modes_show_live_frozen_or_another_seeds_frame():
    env = gym.make(DEFAULT_ENV_ID, obs_mode="pixels", image_size=32, garment_resolution=7)
    try:
        spy = PixelSpy(env, 0)
        run_episode(env, spy, 0, max_steps=8)
        live = spy.frames
        run_episode(env, spy, 0, max_steps=8, pixels="frozen")
        frozen = spy.frames
        run_episode(env, spy, 0, max_steps=8, pixels="shuffled")
        shuffled = spy.frames
        other, _ = env.reset(seed=shuffled_seed(0))
    finally:
        env.close()
    assert not all(np.array_equal(live[0], f) for f in live)  # the arm moves in view
    np.testing.assert_array_equal(frozen[0], live[0])
    assert all(np.array_equal(frozen[0], f) for f in frozen)
    assert all(np.array_equal(other["pixels"], f) for f in shuffled)
    assert not np.array_equal(other["pixels"], live[0])
    with pytest.raises(ValueError, match="pixels must be one of live, frozen, shuffled"):
        run_episode(env, spy, 0, pixels="blind")


def test_frozen_pixels_need_pixel_observations(state_env):
    with pytest.raises(ValueError, match="pixel observations"):
        run_episode(state_env, make_policy("expert", state_env, seed=0), 0, pixels="frozen")


def _close(a, b, path=""):
    """Equal, floats to 1e-9 relative (the reference track's last bits changed)."""
    if isinstance(b, dict):
        assert set(a) == set(b) | (set(a) - set(b)), path
        for key in b:
            if key not in TIMING_KEYS:
                _close(a[key], b[key], f"{path}.{key}")
    elif isinstance(b, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(b, float):
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), (path, a, b)
    else:
        assert a == b, (path, a, b)


def test_the_independent_checks_sit_beside_the_baseline():
    import ast

    for name, tests in INDEPENDENT_CHECKS.items():
        tree = ast.parse((Path(__file__).parent / name).read_text())
        defined = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
        assert set(tests) <= defined, f"{name} lost {sorted(set(tests) - defined)}"


@pytest.mark.slow
def test_evaluate_gives_the_demonstrator_s_results_recorded_before_the_runner():
    from dpl_aug_env.evaluation import evaluate

    expert = evaluate(
        "expert", episodes=2, first_seed=0, progress=False, env_id=V0_ENV_ID
    ).to_json()
    _close(expert["per_episode"], BASELINE["evaluate_expert"]["per_episode"][:2])


class FeedsSARNN(EpisodeObserver):
    """Shows ``policy`` every observation of an episode someone else acts in; keeps its actions."""

    def __init__(self, policy):
        self.policy, self.actions = policy, []

    def on_reset(self, env, obs, info):
        """Reset the policy on the seed's first frame."""
        self.policy.reset()
        self.actions.append(self.policy.act(obs))

    def on_step(self, env, transition):
        """Act on the next observation."""
        if not (transition.terminated or transition.truncated):
            self.actions.append(self.policy.act(transition.next_obs))


def sarnn_on_the_demonstrators_frames(steps=SARNN_OPEN_LOOP_STEPS):
    """Return v0's packaged SARNN's (steps + 1, 9) joint targets on the demonstrator's seed 0.

    The demonstrator acts; the SARNN only watches (camera and joints), so its outputs depend on
    the renderer and its own arithmetic, not on a closed loop that turns a last digit into
    another grasp.
    """
    env = gym.make(V0_ENV_ID, obs_mode="pixels")
    try:
        feed = FeedsSARNN(make_policy("sarnn", env))
        run_episode(env, make_policy("expert", env, seed=0), 0, max_steps=steps, observers=[feed])
    finally:
        env.close()
    return np.stack(feed.actions).astype(np.float64)


@pytest.mark.slow
def test_the_sarnn_computes_the_joint_targets_recorded_for_the_demonstrator_s_frames():
    recorded = np.asarray(BASELINE["sarnn_open_loop"]["joint_targets"])
    np.testing.assert_allclose(
        sarnn_on_the_demonstrators_frames(), recorded, rtol=0, atol=SARNN_OPEN_LOOP_TOLERANCE
    )


@pytest.mark.slow
def test_table1_gives_the_results_recorded_before_the_runner():
    from dpl_aug_env.table1 import Condition, run_table1

    result, _ = run_table1(
        "expert",
        episodes=2,
        conditions=[Condition("linear", 2.0), Condition("mpc", 2.0)],
        progress=False,
        env_id=V0_ENV_ID,
    )
    result = json_ready(result)
    for ours, theirs in zip(result["conditions"], BASELINE["table1_expert"]["conditions"],
                            strict=True):  # fmt: skip
        _close(ours["per_episode"], theirs["per_episode"][:2], ours["label"])


@pytest.mark.slow
def test_two_workers_give_the_json_of_one():
    from dpl_aug_env.evaluation import evaluate
    from dpl_aug_env.table1 import Condition, run_table1

    def table(workers):
        result, traces = run_table1(
            "expert",
            episodes=3,
            conditions=[Condition("mpc", 2.0)],
            progress=False,
            max_steps=12,
            workers=workers,
            env_id=V0_ENV_ID,
        )
        for row in result["conditions"]:
            for episode in row["per_episode"]:
                for key in TIMING_KEYS:
                    episode.pop(key)
            for key in TIMING_KEYS:
                row.pop(key)
        return json.dumps(json_ready(result), sort_keys=True), traces

    serial, serial_traces = table(1)
    parallel, parallel_traces = table(2)
    assert serial == parallel
    np.testing.assert_array_equal(
        serial_traces["mpc 2x"]["log"]["position"], parallel_traces["mpc 2x"]["log"]["position"]
    )
    one = evaluate("sarnn", episodes=2, progress=False, env_id=V0_ENV_ID).to_json()
    two = evaluate("sarnn", episodes=2, progress=False, workers=2, env_id=V0_ENV_ID).to_json()
    assert one == two
    assert [episode["success"] for episode in one["per_episode"]] == [True, True]


def test_replay_policy_plays_its_actions_open_loop():
    from dpl_aug_env.policies.replay import ReplayPolicy

    actions = np.arange(27, dtype=np.float32).reshape(3, 9)
    policy = ReplayPolicy(actions)
    policy.reset()
    assert not policy.done
    np.testing.assert_array_equal(policy.reference(None, 4), actions[[0, 1, 2, 2]])
    assert [policy.act({"pixels": None})[0] for _ in range(4)] == [0, 9, 18, 18]  # then held
    assert policy.done
    policy.reset()
    policy.reference(None, 2, advance=True)
    np.testing.assert_array_equal(policy.act(), actions[1])
    with pytest.raises(ValueError, match="actions must be"):
        ReplayPolicy(np.zeros(9))


@pytest.mark.slow
def test_replaying_a_seeds_demonstration_on_that_seed_is_the_demonstration():
    from dpl_aug_env.evaluation import evaluate

    expert = evaluate("expert", episodes=1, first_seed=7, progress=False).to_json()
    replay = evaluate("replay", episodes=1, first_seed=7, progress=False, replay_seed=7).to_json()
    assert replay["per_episode"] == expert["per_episode"]
    assert replay["replay_seed"] == 7


def _step_with(info, step=1):
    from dpl_aug_env.rollout import Transition

    return Transition(step, None, np.zeros(9, np.float32), None, 0.0, False, False, info)


def test_stage_observer_keeps_the_furthest_stage_reached():
    from dpl_aug_env.evaluation import StageObserver

    held = {"is_grasped": True, "garment_out_of_drum": 0.2, "garment_in_basket": 0.0}
    out = {"is_grasped": True, "garment_out_of_drum": 0.5, "garment_in_basket": 0.0}
    dropped = {"is_grasped": False, "garment_out_of_drum": 0.0, "garment_in_basket": 0.0}
    in_basket = {"is_grasped": False, "garment_out_of_drum": 1.0, "garment_in_basket": 0.9}
    observer = StageObserver(in_basket_fraction=0.9)
    observer.on_reset(None, None, {"is_grasped": False})
    assert observer.stage(False) == "not_grasped"
    observer.on_step(None, _step_with(held))
    assert observer.stage(False) == "grasped"
    observer.on_step(None, _step_with(out, 2))
    observer.on_step(None, _step_with(dropped, 3))  # the garment fell back: the stage stays
    assert observer.stage(False) == "out_of_drum"
    observer.on_step(None, _step_with(in_basket, 4))
    assert observer.stage(False) == "in_basket" and observer.stage(True) == "success"
    observer.on_reset(None, None, {"is_grasped": False})
    assert observer.stage(False) == "not_grasped"  # a reset forgets the last episode
    observer.on_reset(None, None, {})
    observer.on_step(None, _step_with(in_basket))
    assert observer.stage(True) is None  # an env that does not report the garment


def test_evaluation_counts_episodes_by_stage():
    from dpl_aug_env.evaluation import STAGES, EpisodeResult, EvaluationResult

    stages = ["success", "grasped", "success", "not_grasped"]
    results = [EpisodeResult(s, stage == "success", 1.0, 1, 0, stage)
               for s, stage in enumerate(stages)]  # fmt: skip
    evaluation = EvaluationResult("expert", 4, 0.5, 1.0, [0.15, 0.85], results)
    counts = evaluation.to_json()["stages"]
    assert list(counts) == list(STAGES)
    assert counts == {"not_grasped": 1, "grasped": 1, "out_of_drum": 0, "in_basket": 0,
                      "success": 2}  # fmt: skip
    assert evaluation.summary().endswith("failures by furthest stage: not_grasped 1, grasped 1")
    results[0].stage = None
    unknown = EvaluationResult("expert", 4, 0.5, 1.0, [0.15, 0.85], results)
    assert unknown.to_json()["stages"] is None


def test_smoothing_resolves_the_command_line_defaults_and_refuses_bad_settings():
    from dpl_aug_env.playback import Playback

    assert Playback.resolve() is None  # 1x without a smoother: the bare env
    assert Playback.resolve(2.0) == Playback(2.0, "linear", 1, {})
    assert Playback.resolve(1.0, "mpc") == Playback(1.0, "mpc", 5, {})
    assert Playback.resolve(1.0, "mpc", 3, {"solver": "osqp"}).options == {"solver": "osqp"}
    with pytest.raises(ValueError, match=r"known smoothers: .*mpc"):
        Playback.resolve(1.0, "spline")
    with pytest.raises(ValueError, match="smoother options need a smoother"):
        Playback.resolve(1.0, None, None, {"solver": "osqp"})
    with pytest.raises(ValueError, match="a preview needs a smoother"):
        Playback.resolve(1.0, None, 5)
    assert Playback.resolve(2.0, None, 3) == Playback(2.0, "linear", 3, {})
    with pytest.raises(ValueError, match="speed must be"):
        Playback.resolve(float("nan"), "mpc")
    with pytest.raises(ValueError, match="preview must be an int >= 1"):
        Playback.resolve(1.0, "linear", 0)


def test_evaluate_through_the_wrapper_plays_the_policy_at_its_speed():
    from dpl_aug_env.evaluation import evaluate
    from dpl_aug_env.playback import Playback
    from dpl_aug_env.policies.factory import make_policy
    from dpl_aug_env.rollout import run_episode
    from dpl_aug_env.wrappers import SpeedSmoothingWrapper

    settings = dict(episodes=1, first_seed=3, progress=False, max_steps=30,
                    env_kwargs={"garment_resolution": 5})  # fmt: skip
    bare = evaluate("expert", **settings).to_json()
    fast = evaluate("expert", smoothing=Playback.resolve(2.0, "mpc"), **settings).to_json()
    assert "smoother" not in bare
    assert (fast["speed"], fast["smoother"], fast["preview"]) == (2.0, "mpc", 5)
    # 30 steps of 10 Hz waypoints: 3 s at 1x, 1.5 s at 2x (no success in 30 steps).
    assert bare["per_episode"][0]["task_time_s"] == pytest.approx(3.0)
    assert fast["per_episode"][0]["task_time_s"] == pytest.approx(1.5)
    env = SpeedSmoothingWrapper(
        gym.make("dpl_aug_env/GarmentPickPlace-v1", garment_resolution=5),
        speed=2.0, smoother="mpc", preview=5,
    )  # fmt: skip
    outcome = run_episode(env, make_policy("expert", env, seed=3), 3, max_steps=30)
    contacts = outcome.final_info["arm_washer_contacts"]
    assert fast["per_episode"][0]["arm_washer_contact_ticks"] == contacts
    assert fast["per_episode"][0]["steps"] == outcome.steps == 30


@pytest.mark.slow
def test_a_replay_through_the_wrapper_replays_the_bare_env_s_demonstration():
    from dpl_aug_env.evaluation import evaluate
    from dpl_aug_env.playback import Playback

    settings = dict(episodes=1, first_seed=4, progress=False, max_steps=12, replay_seed=4,
                    env_kwargs={"garment_resolution": 5})  # fmt: skip
    smoothed = evaluate("replay", smoothing=Playback.resolve(1.0, "mpc"), **settings).to_json()
    episode = smoothed["per_episode"][0]
    assert (episode["steps"], smoothed["smoother"], smoothed["replay_seed"]) == (12, "mpc", 4)
    assert episode["task_time_s"] == pytest.approx(1.2)


def test_checkpoint_identity_names_a_packaged_checkpoint_the_same_on_every_machine(
    tmp_path, monkeypatch
):
    import hashlib

    from dpl_aug_env.policies.checkpoint import default_checkpoint_path
    from dpl_aug_env.policies.identity import checkpoint_identity, resolve_checkpoint

    packaged = default_checkpoint_path("dpl_aug_env/GarmentPickPlace-v1")
    identity = checkpoint_identity(packaged)
    assert identity == {
        "checkpoint": f"dpl_aug_env/policies/checkpoints/{packaged.name}",
        "checkpoint_sha256": hashlib.sha256(packaged.read_bytes()).hexdigest(),
    }
    # Passed back from a directory that holds no such relative path, it is the packaged file.
    monkeypatch.chdir(tmp_path)
    assert Path(resolve_checkpoint(identity["checkpoint"])) == packaged
    # Another file keeps the path it was given; its digest is of its own bytes.
    copy = tmp_path / "mine.pt"
    copy.write_bytes(packaged.read_bytes()[:100])
    assert checkpoint_identity("mine.pt") == {
        "checkpoint": "mine.pt",
        "checkpoint_sha256": hashlib.sha256(copy.read_bytes()).hexdigest(),
    }
    assert checkpoint_identity(None) == {"checkpoint": None}
    # The packaged form reaches only files directly in the package's checkpoint folder.
    for outside in ("dpl_aug_env/policies/checkpoints/../sarnn.py",
                    "dpl_aug_env/policies/checkpoints/missing.pt"):  # fmt: skip
        with pytest.raises(ValueError, match="does not exist"):
            resolve_checkpoint(outside)


def test_reported_simulated_times_are_rounded_to_the_control_period():
    from dpl_aug_env.evaluation import EpisodeResult, EvaluationResult, round_time

    assert round_time(31.100000000006684) == 31.1
    assert repr(round_time(17.399999999999675)) == "17.4"
    assert round_time(0.0126) == 0.015 and round_time(None) is None
    assert math.isnan(round_time(math.nan))
    episodes = [EpisodeResult(0, True, 31.100000000006684, 311),
                EpisodeResult(1, True, 31.100000000006684, 311)]  # fmt: skip
    result = EvaluationResult("expert", 2, 1.0, 31.100000000006684, [0.5, 1.0], episodes)
    payload = json.loads(json.dumps(result.to_json()))
    assert payload["mean_task_time_s"] == 31.1
    assert [e["task_time_s"] for e in payload["per_episode"]] == [31.1, 31.1]
    assert '"mean_task_time_s": 31.1,' in json.dumps(result.to_json())
