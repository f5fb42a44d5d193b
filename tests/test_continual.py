"""A miniature continual-learning loop, end to end on real rollouts, and its bad inputs."""

from __future__ import annotations

import json

import pytest
import torch

from dpl_aug_env.cli import main
from dpl_aug_env.continual import ROUND_KEYS, ContinualConfig, format_continual, run_continual
from dpl_aug_env.data import collect
from dpl_aug_env.policies import load_checkpoint


@pytest.fixture(autouse=True)
def _restore_threads():
    previous = torch.get_num_threads()
    yield
    torch.set_num_threads(previous)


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
    assert "| round | success |" in capsys.readouterr().out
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
    # The fine-tuned policy starts from the packaged one: same normalisation, new weights.
    tuned = load_checkpoint(work / "round1.pt")
    assert tuned.metadata["continual_round"] == 1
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
    ],
)
def test_bad_settings_are_named(changes, message):
    with pytest.raises(ValueError, match=message):
        tiny(**changes)


def test_missing_demonstrations_are_reported(tmp_path):
    with pytest.raises(ValueError, match=r"no dataset 'test/none-v0'"):
        run_continual(tiny(), tmp_path / "w", demos="test/none-v0", demos_root=tmp_path,
                      progress=False)  # fmt: skip


def test_the_packaged_fast_v0_checkpoint_is_a_fine_tune_of_the_v0_one():
    from dpl_aug_env.policies.checkpoint import CHECKPOINT_DIR

    base = load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v0.pt")
    fast = load_checkpoint(CHECKPOINT_DIR / "sarnn_garment_v0_2x.pt")
    assert fast.metadata["continual_round"] == 1
    assert fast.model_config == base.model_config
    # Fine-tuning keeps the starting checkpoint's normalisation and changes the weights.
    assert (fast.normalizer.low == base.normalizer.low).all()
    changed = [
        name for name, value in fast.state_dict.items()
        if not torch.equal(value, base.state_dict[name])
    ]  # fmt: skip
    assert changed


def test_data_all_fine_tunes_on_the_demonstrations_too(demos, tmp_path):
    result = run_continual(
        tiny(data="all", compare_sped_up=False), tmp_path / "work", demos="test/demos-v0",
        demos_root=demos, progress=False, log=lambda s: None,
    )  # fmt: skip
    training = result["rounds"][1]["training"]
    assert training["data"] == ["test/demos-v0", "dpl_aug_env/continual-round1-v0"]
    assert training["train_episodes"] == 2  # one demonstration and one rollout
    assert result["sped_up"] is None
