"""The demonstrations curve: each count trained and evaluated once, then reused.

Run with ``python -m pytest studies/demos_curve`` (pytest puts this folder on ``sys.path``).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from demos_curve import plot_demos_curve, run_demos_curve

from dpl_aug_env.data import collect
from dpl_aug_env.policies import TrainConfig, load_checkpoint

ENV_ID = "dpl_aug_env/GarmentPickPlace-v0"
SMALL = {"image_size": 32, "garment_resolution": 7}
SHORT = {"env_id": ENV_ID, "env_kwargs": SMALL, "keep": "all", "max_steps": 8, "progress": False}


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """Two short demonstrations (keep all) under a fresh root."""
    root = tmp_path_factory.mktemp("demos")
    result = collect("expert", "dpl_aug_env/demos-v0", root=root, episodes=2, **SHORT)
    return root, result


def test_demos_curve_trains_and_evaluates_each_count_then_reuses_them(demos, tmp_path):
    root, _ = demos
    config = TrainConfig(epochs=1, threads=1, val_fraction=0.0, image_augmentation=None)
    args = (["dpl_aug_env/demos-v0"], [2, 1], tmp_path / "curve", config)
    options = dict(root=root, episodes=1, max_steps=2, pixels=("frozen",), progress=False)
    curve = run_demos_curve(*args, **options)
    assert curve["env_id"] == ENV_ID and curve["complete"]
    assert [p["demos"] for p in curve["points"]] == [1, 2]
    assert [p["train_episodes"] for p in curve["points"]] == [1, 2]
    for point in curve["points"]:
        assert point["frozen"]["episodes"] == 1 and point["frozen"]["successes"] == 0  # 2 steps
        assert point["frozen"]["success_ci95"][1] > 0.5
    assert curve["replay"]["episodes"] == 1
    evaluations = sorted((tmp_path / "curve").glob("*.eval.json"))
    assert len(evaluations) == 3
    stamps = [p.stat().st_mtime_ns for p in evaluations]
    again = run_demos_curve(*args, **options)
    assert again["points"] == curve["points"]
    assert [p.stat().st_mtime_ns for p in evaluations] == stamps  # reused, not rerun
    assert plot_demos_curve(curve, tmp_path / "curve.png").stat().st_size > 0
    with pytest.raises(ValueError, match="trained with another recipe or data"):
        run_demos_curve(*args[:3], TrainConfig(**{**config.to_dict(), "epochs": 2}), **options)
    with pytest.raises(ValueError, match="another architecture"):
        run_demos_curve(*args, **options, model_overrides={"heatmap_size": 0.02})
    encoder = Path(curve["points"][0]["checkpoint"])
    with pytest.raises(ValueError, match="k_dim shape the position encoder"):
        run_demos_curve(*args, **options, model_overrides={"k_dim": 2}, attention_init=encoder)
    with pytest.raises(ValueError, match="trained with attention_init None"):
        run_demos_curve(*args, **options, attention_init=encoder)
    frozen = TrainConfig(**{**config.to_dict(), "freeze_attention": True, "image_weight": 0.0})
    around = run_demos_curve(["dpl_aug_env/demos-v0"], [1], tmp_path / "around", frozen,
                             **options, attention_init=encoder)  # fmt: skip
    trained = load_checkpoint(around["points"][0]["checkpoint"])
    assert trained.metadata["attention_init"] == str(encoder)
    assert trained.metadata["points_computed_once"] is True
    with pytest.raises(ValueError, match="holds 2 episodes, fewer than the count 3"):
        run_demos_curve(args[0], [3], *args[2:], **options)
    with pytest.raises(ValueError, match="counts must be distinct"):
        run_demos_curve(args[0], [1, 1], *args[2:], **options)
    with pytest.raises(ValueError, match="pixels must be among"):
        run_demos_curve(*args, **{**options, "pixels": ("blind",)})
