"""A miniature continual-learning loop, end to end on real rollouts, and its bad inputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from dpl_aug_env.cli import main
from dpl_aug_env.continual import (
    ROUND_KEYS,
    ContinualConfig,
    compare_rounds,
    format_continual,
    plan_next_round,
    round_kept,
    run_continual,
)
from dpl_aug_env.data import collect, episode_metadata, open_dataset
from dpl_aug_env.policies import load_checkpoint
from dpl_aug_env.policies.checkpoint import default_checkpoint_path
from dpl_aug_env.policies.sarnn import native_bfloat16
from dpl_aug_env.policies.train import TrainConfig
from dpl_aug_env.stats import paired_success_test

pytestmark = pytest.mark.usefixtures("restore_torch_threads")


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    collect("expert", "test/demos-v0", root=root, episodes=1, keep="all", max_steps=10,
            progress=False)  # fmt: skip
    return root


def tiny(**changes):
    settings = dict(
        rounds=1, episodes=1, keep="all", preview=3, epochs=1, eval_episodes=1, max_steps=8,
        threads=1, val_fraction=0.0,
    )  # fmt: skip
    settings.update(changes)
    return ContinualConfig(**settings)


@pytest.mark.slow
def test_one_round_runs_end_to_end_and_resumes(demos, tmp_path, capsys):
    work, report = tmp_path / "work", tmp_path / "continual.json"
    code = main(
        ["continual", "--rounds", "1", "--episodes", "1", "--keep", "all", "--preview", "3",
         "--epochs", "1", "--eval-episodes", "1", "--max-steps", "8", "--threads", "1",
         "--val-fraction", "0", "--demos", "test/demos-v0", "--demos-root", str(demos),
         "--out", str(work), "--quiet", "--json", str(report)]
    )  # fmt: skip
    assert code == 0
    assert "| round | augmented at | kept | success |" in capsys.readouterr().out
    result = json.loads(report.read_text())
    assert [row["round"] for row in result["rounds"]] == [0, 1]
    for row in result["rounds"]:
        assert set(ROUND_KEYS) <= set(row)
        assert row["eval_episodes"] == 1 and row["mean_abs_jerk"] > 0
    first = result["rounds"][1]
    assert first["collection"]["episodes"] == 1
    assert first["training"]["epochs_run"] == 1
    assert first["training"]["data"] == ["dpl_aug_env/continual-round1-v0"]
    assert result["sped_up"]["speed"] == 2.0
    assert first["speed"] == 2.0 and first["target_speedup"] == 2.0
    assert first["start_checkpoint"] == str(default_checkpoint_path())
    assert first["accepted"] is (
        first["success_rate"] >= result["rounds"][0]["success_rate"] - 0.05
    )
    assert first["vs_round0"]["success_test"]["episodes"] == 1
    assert result["stopped"] is None and result["baseline"] == []
    # The fine-tuned policy starts from the packaged one: same normalisation, new weights,
    # trained by the packaged one's recipe (its frozen attention, its image loss; its
    # convolution precision unless this CPU would emulate it).
    tuned = load_checkpoint(work / "round1.pt")
    assert tuned.metadata["continual_round"] == 1
    recipe = load_checkpoint(default_checkpoint_path()).metadata["train_config"]
    for key in ("freeze_attention", "image_loss_fraction"):
        assert tuned.metadata["train_config"][key] == recipe[key]
    native = recipe["conv_precision"] == "float32" or native_bfloat16()
    used = recipe["conv_precision"] if native else "float32"
    assert tuned.metadata["train_config"]["conv_precision"] == first["training"]["conv_precision"]
    assert first["training"]["conv_precision"] == used
    assert tuned.metadata["train_config"]["lr"] == 1e-3  # the fine-tune's own schedule
    # Started again with the same settings, nothing runs again.
    stamp = (work / "round1.pt").stat().st_mtime_ns
    again = run_continual(
        tiny(), work, demos="test/demos-v0", demos_root=demos, progress=False, log=lambda s: None
    )
    assert (work / "round1.pt").stat().st_mtime_ns == stamp
    assert again["rounds"] == result["rounds"]
    assert "| 0 at 2x, linear |" in format_continual(again)
    # Other settings in the same work directory are refused (the message names --overwrite).
    with pytest.raises(ValueError, match="--overwrite"):
        run_continual(tiny(speed=3.0), work, demos="test/demos-v0", demos_root=demos,
                      progress=False, log=lambda s: None)  # fmt: skip


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"speed": 9.0}, r"speed must be a real number in \[0.25, 8.0\]"),
        ({"smoother": "spline"}, "available: "),
        ({"data": "old"}, "data must be one of"),
        ({"rounds": 0}, "rounds must be an int"),
        ({"keep": "some"}, "keep must be"),
        ({"val_fraction": 1.0}, "val_fraction"),
        ({"max_success_drop": 1.5}, "max_success_drop must be None or a fraction"),
        ({"on_reject": "retry"}, "on_reject must be one of"),
        ({"min_speed": 1.0}, "min_speed must be a number > 1"),
        ({"speed": 1.0, "baseline": True}, "baseline needs speed > 1"),
        ({"baseline": True, "baseline_rounds": (0,)}, "baseline_rounds must be None or round"),
        ({"baseline": True, "baseline_rounds": ()}, "baseline_rounds must be None or round"),
        ({"baseline": True, "baseline_rounds": (2,)}, r"name a round after the last one"),
        ({"governor": {"max_speed": 3.0}}, "max_speed from the round's speed"),
        ({"governor": {"velocity_fraction": 2.0}}, "velocity_fraction"),
    ],
)
def test_bad_settings_are_named(changes, message):
    with pytest.raises(ValueError, match=message):
        tiny(**changes)


def test_missing_demonstrations_are_reported(tmp_path):
    with pytest.raises(ValueError, match=r"no dataset 'test/none-v0'"):
        run_continual(tiny(), tmp_path / "w", demos="test/none-v0", demos_root=tmp_path,
                      progress=False)  # fmt: skip


def test_the_packaged_fast_checkpoint_is_a_continual_round_of_the_supervised_v1_model():
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

    fast = load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v1_fast.pt")
    default = load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v1_points240.pt")
    assert fast.metadata["continual_round"] == 2 and fast.metadata["speed"] == 1.5
    assert fast.env_id == default.env_id == "dpl_aug_env/GarmentPickPlace-v1"
    # The supervised model's architecture (v1's default widened only its LSTM around it).
    assert fast.model_config.to_dict() == {**default.model_config.to_dict(), "rec_dim": 50}
    assert fast.metadata["train_config"]["freeze_attention"] is True


def test_a_fine_tune_keeps_its_start_s_normalisation_and_changes_its_weights(demos, tmp_path):
    from dpl_aug_env.data import load_training_episodes
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR
    from dpl_aug_env.policies.train import train_sarnn

    base = load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v1_fast.pt")
    train, _, _ = load_training_episodes(["test/demos-v0"], str(demos), 0.0, 0)
    config = TrainConfig(epochs=1, lr=1e-3, threads=1, freeze_attention=True, val_fraction=0.0,
                         image_loss_fraction=0.25)  # fmt: skip
    result = train_sarnn(train, config, val_episodes=train, init=base, out=tmp_path / "ft.pt",
                         plot=False, progress=False)  # fmt: skip
    tuned = load_checkpoint(result.checkpoint)
    assert tuned.model_config == base.model_config
    # Fine-tuning keeps the starting checkpoint's normalisation and changes the weights.
    assert (tuned.normalizer.low == base.normalizer.low).all()
    assert (tuned.normalizer.high == base.normalizer.high).all()
    changed = [
        name for name, value in tuned.state_dict.items()
        if not torch.equal(value, base.state_dict[name])
    ]  # fmt: skip
    assert changed and not any(name.startswith("pos_encoder.") for name in changed)


def test_data_all_fine_tunes_on_the_demonstrations_too(demos, tmp_path):
    result = run_continual(
        tiny(data="all", compare_sped_up=False), tmp_path / "work", demos="test/demos-v0",
        demos_root=demos, progress=False, log=lambda s: None,
    )  # fmt: skip
    training = result["rounds"][1]["training"]
    assert training["data"] == ["test/demos-v0", "dpl_aug_env/continual-round1-v0"]
    assert training["train_episodes"] == 2  # one demonstration and one rollout
    assert result["sped_up"] is None


def _row(index, speed, accepted, checkpoint=None):
    return {"round": index, "speed": speed, "accepted": accepted,
            "checkpoint": checkpoint or f"round{index}.pt"}  # fmt: skip


def test_the_plan_moves_on_from_kept_rounds_and_slows_down_after_a_rejected_one():
    config = tiny(rounds=5, speed=2.0, min_speed=1.3)
    start = plan_next_round([], config, "init.pt")
    assert (start.checkpoint, start.speed, start.target_speedup) == ("init.pt", 2.0, 1.0)
    kept = [_row(1, 2.0, True)]
    plan = plan_next_round(kept, config, "init.pt")
    assert (plan.checkpoint, plan.speed, plan.target_speedup) == ("round1.pt", 2.0, 2.0)
    # A rejected round leaves the start where it was and halves the speed's increment.
    plan = plan_next_round([*kept, _row(2, 2.0, False)], config, "init.pt")
    assert (plan.checkpoint, plan.speed, plan.target_speedup) == ("round1.pt", 1.5, 2.0)
    plan = plan_next_round([*kept, _row(2, 2.0, False), _row(3, 1.5, True)], config, "init.pt")
    assert (plan.checkpoint, plan.speed, plan.target_speedup) == ("round3.pt", 1.5, 3.0)
    # Below min_speed, or with on_reject="stop", the loop ends and says why.
    rows = [*kept, _row(2, 2.0, False), _row(3, 1.5, False)]
    plan = plan_next_round(rows, config, "init.pt")
    assert plan.speed is None and "below min_speed" in plan.stop_reason
    plan = plan_next_round([_row(1, 2.0, False)], tiny(on_reject="stop"), "init.pt")
    assert plan.speed is None and "on_reject=stop" in plan.stop_reason
    assert plan.checkpoint == "init.pt"


def test_a_round_is_kept_within_the_allowed_drop_only():
    assert round_kept(0.50, 0.54, 0.05) and round_kept(0.49, 0.54, 0.05)
    assert not round_kept(0.48, 0.54, 0.05)
    assert round_kept(0.0, 1.0, None)


def _episodes(successes, times, jerks):
    return [
        {"seed": seed, "success": ok, "task_time_s": t, "mean_abs_vel": j / 20,
         "mean_abs_acc": 2.0 + 0.1 * t, "mean_abs_jerk": j}
        for seed, (ok, t, j) in enumerate(zip(successes, times, jerks, strict=True))
    ]  # fmt: skip


def test_rounds_are_compared_on_their_seeds_and_their_common_successes():
    ours, theirs = [1, 1, 0, 1, 0, 1, 1], [1, 0, 1, 1, 0, 1, 1]
    first = {"per_episode": _episodes(ours, [5.0, 6.0, 30.0, 4.0, 30.0, 7.0, 5.5],
                                      [10, 20, 30, 40, 50, 35, 25])}  # fmt: skip
    second = {"per_episode": _episodes(theirs, [10.0, 30.0, 9.0, 8.0, 30.0, 12.0, 9.5],
                                       [20, 22, 18, 21, 19, 24, 16])}  # fmt: skip
    out = compare_rounds(first, second)
    assert out["success_test"] == paired_success_test(ours, theirs)
    # Task time on the seeds both succeed on (0, 3, 5, 6).
    assert out["task_time"] == pytest.approx((5 + 4 + 7 + 5.5) / (10 + 8 + 12 + 9.5) - 1)
    assert out["jerk"] == pytest.approx(210 / 140 - 1)
    assert out["vel"] == pytest.approx(out["jerk"])
    low, high = out["jerk_ci95"]
    assert low <= out["jerk"] <= high
    shifted = {"per_episode": [{**e, "seed": e["seed"] + 1} for e in second["per_episode"]]}
    with pytest.raises(ValueError, match="same seeds"):
        compare_rounds(first, shifted)
    with pytest.raises(ValueError, match="lack"):
        compare_rounds({"per_episode": [{"seed": 0, "success": True}]},
                       {"per_episode": [{"seed": 0, "success": True}]})  # fmt: skip


def test_a_checkpoints_recipe_reads_back_as_its_train_config():
    recorded = load_checkpoint(default_checkpoint_path()).metadata["train_config"]
    recipe = TrainConfig.from_dict({**recorded, "a_key_of_another_version": 1})
    read_back = json.loads(json.dumps(recipe.to_dict()))
    assert {key: read_back[key] for key in recorded} == recorded
    defaults = TrainConfig().to_dict()
    # Fields newer than the checkpoint read back at their defaults.
    assert all(read_back[key] == defaults[key] for key in set(read_back) - set(recorded))
    with pytest.raises(ValueError, match="conv_precision"):
        TrainConfig.from_dict({**recorded, "conv_precision": "int4"})


@pytest.mark.parametrize(
    ("recorded", "native", "asked", "used"),
    [
        ("bfloat16", True, None, "bfloat16"),
        ("bfloat16", False, None, "float32"),  # emulated bf16: several times slower
        ("float32", False, None, "float32"),
        ("bfloat16", False, "bfloat16", "bfloat16"),  # asked for: kept
        ("bfloat16", True, "float32", "float32"),
    ],
)
def test_the_fine_tunes_convolution_arithmetic_suits_the_cpu(
    monkeypatch, recorded, native, asked, used
):
    from dpl_aug_env.continual import _fine_tune_recipe
    from dpl_aug_env.policies import sarnn

    monkeypatch.setattr(sarnn, "native_bfloat16", lambda: native)
    metadata = {"train_config": TrainConfig(conv_precision=recorded).to_dict()}
    recipe = _fine_tune_recipe(metadata, ContinualConfig(conv_precision=asked))
    assert recipe.conv_precision == used
    with pytest.raises(ValueError, match="conv_precision must be None or one of"):
        ContinualConfig(conv_precision="float16")


@pytest.mark.slow
def test_the_baseline_fine_tunes_the_start_on_downsampled_demonstrations(demos, tmp_path):
    result = run_continual(
        tiny(compare_sped_up=False, baseline=True, max_success_drop=None), tmp_path / "work",
        demos="test/demos-v0", demos_root=demos, progress=False, log=lambda s: None,
    )  # fmt: skip
    (baseline,) = result["baseline"]
    assert baseline["round"] == 1 and baseline["factor"] == 2.0
    assert baseline["dataset"] == "dpl_aug_env/continual-baseline1-v0"
    assert baseline["training"]["data"] == ["dpl_aug_env/continual-baseline1-v0"]
    assert baseline["training"]["updates"] == result["rounds"][1]["training"]["updates"] == 1
    assert set(ROUND_KEYS) <= set(baseline)
    paired = baseline["round_vs_baseline"]
    assert paired["success_test"]["episodes"] == 1 and "jerk" in paired
    tuned = load_checkpoint(tmp_path / "work" / "baseline1.pt")
    assert tuned.metadata["init"] == str(default_checkpoint_path())
    assert tuned.metadata["downsample_factor"] == 2.0
    # The downsampled demonstrations live in the run's directory, not beside the source.
    datasets = tmp_path / "work" / "datasets"
    sampled = episode_metadata(open_dataset("dpl_aug_env/continual-baseline1-v0", datasets))
    assert sampled[0]["downsample_factor"] == 2 and len(sampled) == 1
    assert not (demos / "dpl_aug_env" / "continual-baseline1-v0").exists()
    assert "baseline 1: demos every 2" in format_continual(result)


@pytest.mark.slow
def test_baselines_run_for_the_chosen_rounds_and_a_rerun_adds_the_others(demos, tmp_path):
    work, order = tmp_path / "work", []
    run = dict(demos="test/demos-v0", demos_root=demos, progress=False)
    config = dict(compare_sped_up=False, rounds=2, max_success_drop=None, baseline=True)
    first = run_continual(
        tiny(**config, baseline_rounds=(2,)), work, **run, log=order.append
    )  # fmt: skip
    assert [row["round"] for row in first["baseline"]] == [2]
    assert first["baseline"][0]["factor"] == 4.0  # two rounds at 2x
    assert not (work / "baseline1.pt").exists()
    # Every round is evaluated before the first baseline is trained.
    lines = [line.split(":")[0] for line in order]
    assert lines.index("baseline 2 (demonstrations every 4)") > max(
        i for i, line in enumerate(lines) if line.startswith("round 2")
    )
    stamp = (work / "baseline2.pt").stat().st_mtime_ns
    both = run_continual(tiny(**config), work, **run, log=lambda s: None)
    assert [(row["round"], row["factor"]) for row in both["baseline"]] == [(1, 2.0), (2, 4.0)]
    assert (work / "baseline2.pt").stat().st_mtime_ns == stamp


def test_a_budget_that_cuts_the_schedule_is_reported_with_the_learning_rate_left(demos, tmp_path):
    lines = []
    config = tiny(compare_sped_up=False, epochs=4, train_minutes=1e-6, max_success_drop=None)
    result = run_continual(
        config, tmp_path / "work", demos="test/demos-v0", demos_root=demos, progress=False,
        log=lines.append,
    )  # fmt: skip
    training = result["rounds"][1]["training"]
    assert training["epochs_run"] == 1
    assert training["final_lr"] == pytest.approx(config.lr)  # epoch 0 of the cosine
    (warning,) = [line for line in lines if "budget ended" in line]
    assert warning.startswith("round1: the ") and "epoch 1 of 4" in warning
    assert f"{config.lr:.2g}" in warning and "--epochs" in warning


@pytest.mark.slow
def test_a_rejected_round_is_retried_slower_from_the_last_kept_policy(demos, tmp_path):
    work = tmp_path / "work"
    run = dict(demos="test/demos-v0", demos_root=demos, progress=False, log=lambda s: None)
    run_continual(tiny(compare_sped_up=False), work, **run)
    # Round 1 as if its success had fallen too far: the state file says it was not kept.
    state = json.loads((work / "state.json").read_text())
    state["rounds"][1]["accepted"] = False
    (work / "state.json").write_text(json.dumps(state))
    lines = []
    asked = tiny(compare_sped_up=False, baseline=True, baseline_rounds=(1,))
    none = run_continual(asked, work, **{**run, "log": lines.append})
    assert none["baseline"] == [] and not (work / "baseline1.pt").exists()
    assert "baseline 1: none, round 1 was not kept" in lines
    result = run_continual(tiny(compare_sped_up=False, rounds=2), work, **run)
    second = result["rounds"][2]
    assert second["speed"] == 1.5  # halfway from 2x to 1x
    assert second["start_checkpoint"] == str(default_checkpoint_path())  # not round 1's
    assert second["target_speedup"] == 1.5
    assert load_checkpoint(work / "round2.pt").metadata["init"] == str(default_checkpoint_path())
    assert result["stopped"] is None
    # One more rejection would go below min_speed (1.25 < 1.3): the loop stops and says why.
    state = json.loads((work / "state.json").read_text())
    state["rounds"][2]["accepted"] = False
    state["settings"]["config"]["min_speed"] = 1.3
    (work / "state.json").write_text(json.dumps(state))
    stopped = run_continual(tiny(compare_sped_up=False, rounds=3, min_speed=1.3), work, **run)
    assert [row["round"] for row in stopped["rounds"]] == [0, 1, 2]
    assert "below min_speed" in stopped["stopped"]
    assert "Stopped: round 2" in format_continual(stopped)


def test_a_run_written_before_rounds_could_be_rejected_resumes_as_it_ran(demos, tmp_path):
    work = tmp_path / "work"
    run = dict(demos="test/demos-v0", demos_root=demos, progress=False, log=lambda s: None)
    config = tiny(compare_sped_up=False, rounds=1, max_steps=4, max_success_drop=None)
    run_continual(config, work, **run)
    state = json.loads((work / "state.json").read_text())
    for key in ("max_success_drop", "on_reject", "min_speed", "governor", "baseline"):
        del state["settings"]["config"][key]
    (work / "state.json").write_text(json.dumps(state))
    stamp = (work / "round1.pt").stat().st_mtime_ns
    again = run_continual(config, work, **run)  # it kept every round: the same settings
    assert (work / "round1.pt").stat().st_mtime_ns == stamp
    assert [row["round"] for row in again["rounds"]] == [0, 1]
    with pytest.raises(ValueError, match="--overwrite"):  # a drop limit it did not run with
        run_continual(tiny(compare_sped_up=False, rounds=1, max_steps=4), work, **run)


@pytest.mark.slow
def test_a_governed_round_counts_the_pace_its_rollouts_ran_at(demos, tmp_path):
    config = tiny(compare_sped_up=False, governor={"velocity_fraction": 0.2}, max_steps=12)
    result = run_continual(
        config, tmp_path / "work", demos="test/demos-v0", demos_root=demos, progress=False,
        log=lambda s: None,
    )  # fmt: skip
    first = result["rounds"][1]
    metas = episode_metadata(
        open_dataset("dpl_aug_env/continual-round1-v0", tmp_path / "work" / "datasets")
    )
    assert metas[0]["governor"] == {**config.governor, "max_speed": 2.0}
    assert first["achieved_speed"] == pytest.approx(np.mean([m["mean_speed"] for m in metas]))
    assert 1.0 <= first["achieved_speed"] <= 2.0
    assert first["target_speedup"] == first["achieved_speed"] and first["speed"] == 2.0
    assert "governed (ran at" in format_continual(result)


def test_a_run_from_a_packaged_checkpoint_resumes_in_another_checkout():
    from dpl_aug_env.continual import _plan

    here = {"initial": "/work/a/dpl_aug_env/policies/checkpoints/x.pt", "config": {"rounds": 2}}
    there = {"initial": "/tmp/b/dpl_aug_env/policies/checkpoints/x.pt", "config": {"rounds": 3}}
    assert _plan(here) == _plan(there)
    other = {"initial": "/tmp/b/dpl_aug_env/policies/checkpoints/y.pt", "config": {"rounds": 3}}
    mine = {"initial": "/tmp/b/runs/x.pt", "config": {"rounds": 3}}
    assert _plan(here) != _plan(other) and _plan(here) != _plan(mine)


def test_a_run_resumes_from_its_demonstrations_wherever_they_lie_and_not_from_other_ones():
    from dpl_aug_env.continual import _check_same_demos, _plan

    here = {"initial": "a.pt", "demos_root": "out/data", "config": {"rounds": 2}}
    there = {"initial": "a.pt", "demos_root": "/work/main/out/data", "config": {"rounds": 2}}
    assert _plan(here) == _plan(there)
    state = {"demos_episodes": [0, 1, 2], "demos_task_time_s": 33.0625}
    _check_same_demos(state, Path("w"), "d-v1", [0, 1, 2], 33.0625)
    _check_same_demos({"rounds": []}, Path("w"), "d-v1", [0, 1], 30.0)  # nothing recorded yet
    with pytest.raises(ValueError, match=r"other demonstrations of d-v1 \(episodes \[0, 1, 2\]"):
        _check_same_demos(state, Path("w"), "d-v1", [0, 1, 3], 33.0625)
    with pytest.raises(ValueError, match="--demos-root"):
        _check_same_demos(state, Path("w"), "d-v1", [0, 1, 2], 33.07)


def test_the_state_file_reads_back_as_it_was_written(tmp_path):
    from dpl_aug_env.continual import STATE_VERSION, ContinualState

    state = ContinualState(
        {"env_id": "e", "config": {"rounds": 1}},
        rounds={0: {"round": 0}, 1: {"round": 1}, 2: {"round": 2}},
        baselines={1: {"round": 1, "factor": 2.0}},
        demos_task_time_s=30.5,
        demos_episodes=[0, 1],
        wall_time_s=12.0,
    )
    path = tmp_path / "state.json"
    state.save(path)
    written = json.loads(path.read_text())
    assert written["state_version"] == STATE_VERSION
    assert [row["round"] for row in written["rounds"]] == [0, 1]  # round 2 is past the last
    back = ContinualState.load(path)
    assert back.to_json() == state.to_json()
    assert ContinualState.load(tmp_path / "none.json") is None
    # A file written before the layout was numbered (and before the env id) is version 1, v0.
    del written["state_version"], written["settings"]["env_id"]
    old = ContinualState.from_json(written)
    assert old.settings["env_id"] == "dpl_aug_env/GarmentPickPlace-v0" and old.rounds[1]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{not json", "is not readable JSON"),
        ("[1, 2]", "not a continual-learning state file .it holds a list"),
        ('{"rounds": []}', r"not a continual-learning state file \(no settings\)"),
        ('{"settings": {}, "rounds": [{"x": 1}]}', "rounds is not a list of rows"),
        ('{"state_version": 99, "settings": {}, "rounds": []}', "state_version 99"),
    ],
)
def test_a_corrupt_state_file_is_named_with_the_way_out(demos, tmp_path, text, message):
    work = tmp_path / "work"
    work.mkdir()
    (work / "state.json").write_text(text)
    with pytest.raises(ValueError, match=message) as error:
        run_continual(tiny(), work, demos="test/demos-v0", demos_root=demos, progress=False,
                      log=lambda s: None)  # fmt: skip
    assert "--overwrite" in str(error.value) and "state.json" in str(error.value)


def test_continual_takes_the_smoother_options_of_every_smoothing_command(tmp_path, capsys):
    from dpl_aug_env.cli import build_parser
    from dpl_aug_env.continual import _plan

    args = build_parser().parse_args(["continual", "--smoother-option", "solver=osqp"])
    assert args.smoother_option == [("solver", "osqp")] and args.preview is None
    assert ContinualConfig(smoother_options={"solver": "osqp"}).smoother_options == {
        "solver": "osqp"
    }
    # A state file written before the options existed ran without any.
    settings = {"initial": "a.pt", "config": ContinualConfig().to_dict()}
    before = {**settings, "config": {k: v for k, v in settings["config"].items()
                                     if k != "smoother_options"}}  # fmt: skip
    assert _plan(before) == _plan(settings)
    # A bad option ends the command with one line before anything runs.
    code = main(["continual", "--smoother-option", "solver=nope", "--out", str(tmp_path / "w"),
                 "--quiet"])  # fmt: skip
    assert code == 2 and not (tmp_path / "w").exists()
    assert "nope" in capsys.readouterr().err


@pytest.fixture(scope="module")
def finished_demos(tmp_path_factory):
    """Two datasets of one finished demonstration each (the expert, seeds 0 and 1)."""
    root = tmp_path_factory.mktemp("finished")
    for seed, dataset_id in enumerate(("test/done-v0", "test/done-more-v0")):
        collect("expert", dataset_id, root=root, episodes=1, first_seed=seed, progress=False)
    return root


@pytest.mark.slow
def test_the_task_time_of_several_datasets_pools_their_successful_episodes(finished_demos):
    from dpl_aug_env.continual import demos_task_time

    ids = ("test/done-v0", "test/done-more-v0")
    times = [episode_metadata(open_dataset(i, finished_demos))[0] for i in ids]
    assert all(m["success"] for m in times)
    pooled = demos_task_time(ids, finished_demos)
    assert pooled == pytest.approx(np.mean([m["task_time_s"] for m in times]), rel=1e-12)
    only_first = demos_task_time(ids, finished_demos, {"test/done-v0": [0], ids[1]: []})
    assert only_first == pytest.approx(times[0]["task_time_s"], rel=1e-12)
    assert demos_task_time(ids[1], finished_demos) == pytest.approx(times[1]["task_time_s"])


def test_the_demonstrations_default_to_the_datasets_the_checkpoint_names():
    from dpl_aug_env.continual import trained_demos, trained_episode_ids

    three = {"data": {"dataset_ids": ["a/x-v0", "a/y-v0", "a/z-v0"]},
             "train_episodes": ["a/x-v0#0", "a/y-v0#2"], "val_episodes": ["a/x-v0#1"]}  # fmt: skip
    assert trained_demos(three) == ("a/x-v0", "a/y-v0", "a/z-v0")
    assert [trained_episode_ids(three, d) for d in trained_demos(three)] == [[0, 1], [2], None]
    assert trained_demos({"data": {"dataset_ids": ["a/x-v0"]}}) == ("a/x-v0",)
    assert trained_demos({"data": {"dataset_ids": ["runs/d.npz"]}}) == ("dpl_aug_env/demos-v1",)
    assert trained_demos({}) == ("dpl_aug_env/demos-v1",)
    packaged = load_checkpoint(default_checkpoint_path())
    assert trained_demos(packaged.metadata) == tuple(packaged.metadata["data"]["dataset_ids"])


def test_several_demonstration_datasets_are_all_trained_on_and_each_downsampled(demos, tmp_path):
    collect("expert", "test/demos-more-v0", root=demos, episodes=1, keep="all", max_steps=10,
            first_seed=5, progress=False)  # fmt: skip
    both = ["test/demos-v0", "test/demos-more-v0"]
    config = tiny(data="all", compare_sped_up=False, baseline=True, max_success_drop=None)
    run = dict(demos=both, demos_root=demos, progress=False, log=lambda s: None)
    result = run_continual(config, tmp_path / "work", **run)
    assert result["settings"]["demos"] == both
    assert result["demos_episodes"] == dict.fromkeys(both)  # the start names none of them
    training = result["rounds"][1]["training"]
    assert training["data"] == [*both, "dpl_aug_env/continual-round1-v0"]
    assert training["train_episodes"] == 3  # two demonstrations and one rollout
    (baseline,) = result["baseline"]
    parts = ["dpl_aug_env/continual-baseline1-part0-v0", "dpl_aug_env/continual-baseline1-part1-v0"]
    assert baseline["dataset"] == parts == baseline["training"]["data"]
    datasets = tmp_path / "work" / "datasets"
    for part, source in zip(parts, both, strict=True):
        (meta,) = episode_metadata(open_dataset(part, datasets))
        (origin,) = episode_metadata(open_dataset(source, demos))
        assert meta["seed"] == origin["seed"] and meta["downsample_factor"] == 2
    again = run_continual(config, tmp_path / "work", **run)  # resumes: nothing to do
    assert again["rounds"][1]["checkpoint"] == result["rounds"][1]["checkpoint"]
    with pytest.raises(ValueError, match="other settings"):
        run_continual(config, tmp_path / "work", **{**run, "demos": both[:1]})
    with pytest.raises(ValueError, match="non-empty list"):
        run_continual(config, tmp_path / "w2", **{**run, "demos": []})
