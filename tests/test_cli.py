"""The ``dpl-aug`` command line."""

import json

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
    with pytest.raises(SystemExit):
        main(["evaluate", "--episodes", "0"])
    assert "must be an integer >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--policy", "nope"])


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
    assert 0.0 <= payload["success_rate"] <= 1.0
    assert payload["per_episode"][0]["seed"] == 0
    assert "mean_task_time_s" in payload


@pytest.mark.slow
def test_demo_fast_writes_a_video_and_the_documented_json(tmp_path):
    import imageio.v2 as imageio

    path = tmp_path / "demo.json"
    assert main(["demo", "--fast", "--out", str(tmp_path), "--json", str(path)]) == 0
    payload = json.loads(path.read_text())
    assert set(payload) >= {"success", "task_time_s", "steps", "seed", "video"}
    frames = imageio.mimread(payload["video"], memtest=False)
    assert len(frames) == payload["steps"] + 1
    assert frames[0].shape == (240, 320 + 3 * 64, 3)  # the head image scaled by 240 // 64
