"""The ``dpl-aug`` command line."""

import json
from pathlib import Path

import numpy as np
import pytest

from dpl_aug_env.cli import build_parser, main


@pytest.mark.parametrize(
    "argv",
    [[], ["evaluate"], ["bench"], ["bench", "env"], ["bench", "mpc"], ["demo"], ["video"]],
)
def test_help(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args([*argv, "--help"])
    assert exit_info.value.code == 0
    assert "usage: dpl-aug" in capsys.readouterr().out


def test_bad_arguments_exit_with_usage(capsys):
    with pytest.raises(SystemExit, match=r"^2$"):
        main(["evaluate", "--episodes", "0"])
    assert "must be an integer >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit, match=r"^2$"):
        main(["evaluate", "--policy", "nope"])
    assert "--policy: invalid choice: 'nope'" in capsys.readouterr().err


@pytest.mark.slow
def test_evaluate_writes_the_documented_json(tmp_path):
    path = tmp_path / "eval.json"
    assert (
        main(
            [
                "evaluate",
                "--policy",
                "expert-clean",
                "--episodes",
                "1",
                "--seed",
                "0",
                "--json",
                str(path),
            ]
        )
        == 0
    )
    payload = json.loads(path.read_text())
    assert payload["episodes"] == 1
    # The clean demonstrator succeeds on v1's seed 0, in 255 steps (25.5 s).
    successes = sum(episode["success"] for episode in payload["per_episode"])
    assert payload["success_rate"] == successes / payload["episodes"] == 1.0
    assert payload["per_episode"][0]["steps"] == 255
    assert payload["mean_task_time_s"] == pytest.approx(25.5)
    assert payload["per_episode"][0]["seed"] == 0
    assert "mean_task_time_s" in payload
    stage = payload["per_episode"][0]["stage"]
    assert (stage == "success") == (payload["success_rate"] == 1.0)


def test_evaluate_max_steps_cuts_episodes_short(tmp_path):
    path = tmp_path / "eval.json"
    code = main(["evaluate", "--policy", "expert", "--episodes", "1", "--max-steps", "3",
                 "--garment-resolution", "5", "--json", str(path)])  # fmt: skip
    assert code == 0
    payload = json.loads(path.read_text())
    assert payload["max_steps"] == 3
    assert payload["per_episode"][0]["steps"] == 3 and payload["success_rate"] == 0.0
    assert payload["per_episode"][0]["stage"] == "not_grasped"
    assert payload["stages"]["not_grasped"] == 1 and sum(payload["stages"].values()) == 1


@pytest.mark.slow
def test_demo_fast_runs_table1_figures_and_video(tmp_path, capsys):
    import imageio.v2 as imageio

    path = tmp_path / "demo.json"
    assert main(["demo", "--fast", "--out", str(tmp_path), "--json", str(path)]) == 0
    printed = capsys.readouterr().out
    assert "| linear 2x |" in printed and "| mpc 2x |" in printed
    payload = json.loads(path.read_text())
    assert {c["label"] for c in payload["conditions"]} == {
        "linear 1x", "mpc 1x", "linear 2x", "mpc 2x"
    }  # fmt: skip
    for key in ("table1_json", "figure4", "figure5", "video"):
        assert Path(payload[key]).is_file(), key
    table = json.loads(Path(payload["table1_json"]).read_text())
    assert table["settings"]["policy"] == "sarnn" and table["settings"]["max_steps"] == 20
    frames = imageio.mimread(payload["video"], memtest=False)
    # One frame per step plus the first, the last held for a second; the head view (64 px
    # scaled by 240 // 64) stands beside the 240 x 320 scene view.
    assert len(frames) == 20 + 1 + 10
    assert frames[0].shape == (240, 320 + 3 * 64, 3)


def test_video_draws_attention_points_for_sarnn(tmp_path):
    from dpl_aug_env.playback import Playback
    from dpl_aug_env.video import record_rollout

    plain = record_rollout(tmp_path / "a.mp4", "sarnn", seed=0,
                           playback=Playback.resolve(2.0, "mpc"), fast=True,
                           max_steps=3)  # fmt: skip
    assert plain["preview"] == 5 and plain["fps"] == 20.0 and plain["frames"] == 3 + 1 + 10
    import imageio.v2 as imageio

    from dpl_aug_env.policies.visualize import POINT_COLORS

    frame = imageio.mimread(plain["video"], memtest=False)[0]
    head = frame[: 3 * 64, 320:].reshape(-1, 3).astype(int)
    # The first point's colour is drawn on the head view (video compression blurs it a bit).
    assert (np.abs(head - POINT_COLORS[0].astype(int)).sum(axis=1) < 60).any()
    # The caption (policy, speed, smoother, time) is written on a black box, top left, and
    # the legend of the markers below the head view.
    caption = frame[4:16, 6:200].astype(int)
    assert (caption.min(axis=2) > 180).sum() > 50 and (caption.max(axis=2) < 40).sum() > 50
    legend = frame[3 * 64 + 2 : 3 * 64 + 14, 320:].astype(int)
    assert (legend.min(axis=2) > 150).sum() > 30
    with pytest.raises(ValueError, match="mp4"):
        record_rollout(tmp_path / "a.gif", "expert", fast=True, max_steps=1)


def _all_parsers(parser):
    import argparse

    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                yield from _all_parsers(child)


def test_every_option_has_help_text():
    missing = [
        f"{p.prog} {'/'.join(a.option_strings)}"
        for p in _all_parsers(build_parser())
        for a in p._actions
        if a.option_strings and a.dest != "help" and not a.help
    ]
    assert missing == []


def test_demos_offers_exactly_the_demonstrators_the_runner_knows():
    from dpl_aug_env.policies.factory import DEMONSTRATOR_POLICIES

    demos = next(p for p in _all_parsers(build_parser()) if p.prog.endswith(" demos"))
    policy = next(a for a in demos._actions if "--policy" in a.option_strings)
    assert tuple(policy.choices) == DEMONSTRATOR_POLICIES


def test_the_command_line_package_registers_every_documented_command():
    parser = build_parser()
    top = {name for p in [parser] for a in p._actions if hasattr(a, "choices") and a.choices
           for name in a.choices}  # fmt: skip
    expected = {"evaluate", "table1", "video", "attention", "demo", "continual", "bench",
                "demos", "augment", "time-optimal", "train", "rl", "takeover", "backends",
                "rooms"}  # fmt: skip
    assert expected <= top


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--policy", "sarnn", "--checkpoint", "MISSING"],
        ["video", "--policy", "sarnn", "--checkpoint", "MISSING"],
        ["table1", "--policy", "sarnn", "--checkpoint", "MISSING"],
        ["demo", "--checkpoint", "MISSING"],
        ["attention", "--checkpoint", "MISSING"],
        ["continual", "--checkpoint", "MISSING"],
        ["continual", "--init", "MISSING"],
        ["train", "--data", "MISSING.npz", "--out", "OUT/m.pt"],
        ["train", "--data", "x.npz", "--init", "MISSING", "--out", "OUT/m.pt"],
        ["time-optimal", "--data", "dpl_aug_env/missing-v0", "--root", "OUT"],
        ["takeover", "--checkpoint", "MISSING", "--out", "OUT"],
    ],
)
def test_missing_files_end_in_one_line_before_anything_is_created(argv, tmp_path, capsys):
    argv = [a.replace("MISSING", str(tmp_path / "missing")).replace("OUT", str(tmp_path / "o"))
            for a in argv]  # fmt: skip
    if argv[0] in ("demo", "continual"):
        argv += ["--out", str(tmp_path / "o")]
    try:
        code = main(argv)
    except SystemExit as stop:
        code = stop.code
    assert code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert "missing" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_an_empty_checkpoint_is_a_checkpoint_error(tmp_path, capsys):
    empty = tmp_path / "e.pt"
    empty.write_bytes(b"")
    assert main(["evaluate", "--policy", "sarnn", "--checkpoint", str(empty)]) == 2
    err = capsys.readouterr().err
    assert "not a readable SARNN checkpoint" in err and "empty" in err
    assert "evaluate sarnn" not in err  # no progress bar was drawn


def test_a_checkpoint_for_the_demonstrator_is_refused(capsys):
    from dpl_aug_env.policies.checkpoint import default_checkpoint_path

    ckpt = str(default_checkpoint_path())
    assert main(["evaluate", "--policy", "expert", "--checkpoint", ckpt]) == 2
    assert "--checkpoint is for --policy sarnn" in capsys.readouterr().err


def test_a_packaged_checkpoint_named_as_results_name_it_parses_from_any_directory(
    tmp_path, monkeypatch, capsys
):
    from dpl_aug_env.policies.checkpoint import default_checkpoint_path

    packaged = default_checkpoint_path("dpl_aug_env/GarmentPickPlace-v1")
    monkeypatch.chdir(tmp_path)
    argv = ["evaluate", "--checkpoint", f"dpl_aug_env/policies/checkpoints/{packaged.name}"]
    assert build_parser().parse_args(argv).checkpoint == str(packaged)
    with pytest.raises(SystemExit, match=r"^2$"):
        build_parser().parse_args(["evaluate", "--checkpoint", "dpl_aug_env/policies/x.pt"])
    assert "no such file: dpl_aug_env/policies/x.pt" in capsys.readouterr().err


def test_bad_values_name_the_valid_range(capsys):
    for argv, text in (
        (["table1", "--speeds", "9"], "must be a speed in [0.25, 8]"),
        (["evaluate", "--workers", "0"], "must be an integer >= 1"),
        (["evaluate", "--pixels", "blind"], "invalid choice"),
        (["table1", "--smoothers", "nope"], "invalid choice"),
    ):
        with pytest.raises(SystemExit, match=r"^2$"):
            main(argv)
        err = capsys.readouterr().err
        assert text in err and len(err.strip().splitlines()) == 1, err


def test_a_frozen_attention_without_an_init_is_refused_before_anything_is_read(tmp_path, capsys):
    argv = ["train", "--data", "dpl_aug_env/missing-v0", "--root", str(tmp_path / "d"),
            "--out", str(tmp_path / "o" / "m.pt"), "--freeze-attention"]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--freeze-attention keeps a trained position encoder" in err, err
    assert "--attention-init" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_train_refuses_an_init_and_an_attention_init_together(tmp_path, capsys):
    tiny_file = tmp_path / "any.pt"
    tiny_file.write_bytes(b"not read")
    argv = ["train", "--data", "dpl_aug_env/missing-v0", "--root", str(tmp_path / "d"),
            "--out", str(tmp_path / "o" / "m.pt"), "--init", str(tiny_file),
            "--attention-init", str(tiny_file)]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "give one of them" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


def test_compare_pairs_two_evaluations_on_their_common_seeds(tmp_path, capsys):
    def result(path, outcomes, env_id="dpl_aug_env/GarmentPickPlace-v1", pixels="live"):
        episodes = [{"seed": s, "success": ok, "task_time_s": 1.0, "steps": 10}
                    for s, ok in outcomes.items()]  # fmt: skip
        path.write_text(json.dumps({"policy": "sarnn", "env_id": env_id, "pixels": pixels,
                                    "checkpoint": None, "per_episode": episodes}))  # fmt: skip
        return str(path)

    live = result(tmp_path / "a.json", {s: s % 2 == 0 for s in range(12)})
    frozen = result(tmp_path / "b.json", {s: s == 4 for s in range(2, 14)}, pixels="frozen")
    out = tmp_path / "c.json"
    assert main(["compare", live, frozen, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "pixels frozen" in printed and "A only 4, B only 0" in printed
    comparison = json.loads(out.read_text())
    assert comparison["seeds"] == list(range(2, 12))  # only the seeds both ran
    assert comparison["first"]["success_rate"] == 0.5
    assert comparison["second"]["success_rate"] == 0.1
    assert comparison["paired"]["both"] == 1 and comparison["paired"]["neither"] == 5
    assert comparison["paired"]["difference"] == pytest.approx(-0.4)
    low, high = comparison["paired"]["difference_ci95"]
    assert low < -0.4 < high <= 0.0  # B never wins a seed: the difference cannot be positive
    assert "B - A: -40 points" in printed
    other_env = result(tmp_path / "d.json", {0: True}, env_id="dpl_aug_env/GarmentPickPlace-v0")
    disjoint = result(tmp_path / "e.json", {99: True})
    (tmp_path / "f.json").write_text(json.dumps({"conditions": []}))
    for argv, text in (
        ([live, other_env], "different envs"),
        ([live, disjoint], "no seed in common"),
        ([live, str(tmp_path / "f.json")], "not an `evaluate --json` result"),
        ([live, str(tmp_path / "missing.json")], "no evaluate result at"),
    ):
        assert main(["compare", *argv]) == 2
        assert text in capsys.readouterr().err


def test_evaluate_names_the_smoothers_it_knows(capsys):
    assert main(["evaluate", "--smoother", "spline", "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "unknown smoother 'spline'" in err and "mpc" in err and "linear" in err, err
    assert main(["evaluate", "--smoother-option", "solver=osqp", "--episodes", "1"]) == 2
    assert "smoother options need a smoother" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--min-hold-mm", "1.5"],
        ["demos", "--min-hold-mm", "1.5"],
        ["table1", "--mpc-option", "terminal_braking=true"],
        ["ensemble", "a.pt", "--out", "b.pt"],
        ["demos-curve", "--data", "x", "--out-dir", "c"],
        ["augment", "--policy", "expert", "--solver", "osqp"],
    ],
)
def test_the_rejected_variants_and_other_spellings_are_gone(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:  # parsed only: nothing may run
        build_parser().parse_args(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "unrecognized arguments" in err or "invalid choice" in err, err


def _playback_parser(**kwargs):
    import argparse

    from dpl_aug_env.cli.args import add_playback_options

    parser = argparse.ArgumentParser()
    add_playback_options(parser, **kwargs)
    return parser


def test_smoother_option_values_are_typed():
    from dpl_aug_env.cli.args import playback_from_args

    options = ["solver=osqp", "R1=1", "soft_penalty=1e5", "force_qp=true", "mpc_joints=[0,1,2,3,4]"]
    argv = ["--speed", "2", "--smoother", "mpc"]
    for option in options:
        argv += ["--smoother-option", option]
    args = _playback_parser().parse_args(argv)
    playback = playback_from_args(args)
    assert playback.options == {
        "solver": "osqp",
        "R1": 1,
        "soft_penalty": 1e5,
        "force_qp": True,
        "mpc_joints": [0, 1, 2, 3, 4],
    }
    assert isinstance(playback.options["R1"], int)
    assert playback.preview == 5  # the mpc default of every command
    assert playback_from_args(_playback_parser().parse_args([])) is None
    linear = playback_from_args(_playback_parser().parse_args(["--speed", "2"]))
    assert (linear.smoother, linear.preview) == ("linear", 1)


@pytest.mark.parametrize(
    ("option", "message"),
    [
        ("bogus=1", r"the mpc smoother takes no option 'bogus'; its options: horizon"),
        ("solver=nope", r"unknown QP backend 'nope'; installed: .*pip install"),
        ("horizon=0", r"horizon"),
    ],
)
def test_bad_smoother_option_fails_when_parsed(option, message):
    from dpl_aug_env.cli.args import playback_from_args

    args = _playback_parser().parse_args(["--smoother", "mpc", "--smoother-option", option])
    with pytest.raises(ValueError, match=message):
        playback_from_args(args)


def _commands_with(flag):
    """Return the argv prefix (e.g. ``["bench", "env"]``) of every subcommand taking ``flag``."""
    return [
        p.prog.split()[1:]
        for p in _all_parsers(build_parser())
        if any(flag in a.option_strings for a in p._actions)
    ]


def test_every_command_with_env_is_covered():
    commands = {" ".join(argv) for argv in _commands_with("--env")}
    assert {"evaluate", "table1", "video", "demo", "bench env", "demos"} <= commands


@pytest.mark.parametrize("argv", _commands_with("--env"), ids=" ".join)
def test_an_unknown_env_id_is_one_line_listing_the_registered_ones(argv, capsys):
    from dpl_aug_env._registration import ENV_IDS

    with pytest.raises(SystemExit) as exit_info:
        main([*argv, "--env", "dpl_aug_env/Nope-v9"])
    assert exit_info.value.code == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in captured.err, err
    assert "unknown env id 'dpl_aug_env/Nope-v9'; registered ids: " in err
    assert all(env_id in err for env_id in ENV_IDS)


SMOOTHING_COMMANDS = ("evaluate", "table1", "video", "demo", "augment", "continual")
"""Every command that plays a policy through a smoother (augment and continual included)."""


def _help_of(command, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args([command, "--help"])
    return " ".join(capsys.readouterr().out.split())  # unwrapped


@pytest.mark.parametrize("command", SMOOTHING_COMMANDS)
def test_every_smoothing_command_shows_the_same_preview_default_and_option_spelling(
    command, capsys
):
    from dpl_aug_env.playback import MPC_PREVIEW

    text = _help_of(command, capsys)
    assert MPC_PREVIEW == 5  # Table I's preview with v1's default SARNN
    preview = f"--preview P waypoints per step, the MPC's reference; default: {MPC_PREVIEW} for mpc"
    assert preview in text
    assert "--smoother-option KEY=VALUE" in text and "solver=osqp" in text
    assert "--solver " not in text and "--mpc-option" not in text


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["evaluate", "--smoother", "mpc"], "unknown QP backend 'nope'; installed: "),
        (["video", "--speed", "2", "--smoother", "mpc"], "unknown QP backend 'nope'; installed: "),
        (["demo"], "unknown QP backend 'nope'; installed: "),
        (["table1"], "unknown QP backend 'nope'; installed: "),
    ],
    ids=lambda value: value[0] if isinstance(value, list) else "",
)
def test_a_bad_smoother_option_is_one_line_before_any_episode(argv, message, tmp_path, capsys):
    code = main([*argv, "--smoother-option", "solver=nope", "--episodes", "1"]
                if argv[0] != "video" else [*argv, "--smoother-option", "solver=nope",
                                            "--out", str(tmp_path / "v.mp4")])  # fmt: skip
    assert code == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], captured.err
    assert "%|" not in captured.err and captured.out == ""  # no progress bar, no table
    assert not (tmp_path / "v.mp4").exists()
    unknown = main([*argv, "--smoother-option", "bogus=1"] + (["--out", str(tmp_path / "v.mp4")]
                   if argv[0] == "video" else ["--episodes", "1"]))  # fmt: skip
    assert unknown == 2
    assert "takes no option 'bogus'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "module", "function"),
    [
        (["evaluate", "--backend", "ray", "--workers", "2"], "evaluation", "evaluate"),
        (["table1", "--backend", "ray", "--workers", "2"], "table1", "run_table1"),
    ],
    ids=["evaluate", "table1"],
)
def test_backend_reaches_the_episode_runner(argv, module, function, monkeypatch):
    import importlib

    seen = {}

    def runner(*args, **kwargs):
        seen.update(kwargs)
        raise KeyboardInterrupt  # stop before anything is printed or written

    monkeypatch.setattr(importlib.import_module(f"dpl_aug_env.{module}"), function, runner)
    with pytest.raises(KeyboardInterrupt):
        main(argv)
    assert seen["backend"] == "ray" and seen["workers"] == 2
    assert build_parser().parse_args(argv[:1]).backend == "process"


@pytest.mark.parametrize("command", ["evaluate", "table1", "demos"])
def test_an_unknown_backend_is_one_line_naming_the_known_ones(command, capsys):
    with pytest.raises(SystemExit, match=r"^2$"):
        main([command, "--backend", "dask"])
    err = capsys.readouterr().err
    assert "invalid choice: 'dask' (choose from 'process', 'ray')" in err, err
    assert len(err.strip().splitlines()) == 1, err
