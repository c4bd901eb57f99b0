"""Our scene lists against nuscenes-devkit's (the devkit is a test-only dependency)."""

from __future__ import annotations

import pytest

from vdrive_eval.errors import InputError
from vdrive_eval.io.splits import SPLIT_NAMES, scene_filter, split_scenes

splits = pytest.importorskip("nuscenes.utils.splits", reason="nuscenes-devkit is not installed")


@pytest.mark.parametrize("name", ["train", "val", "test", "mini_train", "mini_val"])
def test_split_lists_equal_the_devkit_lists(name):
    assert list(split_scenes(name)) == list(getattr(splits, name))


def test_split_sizes_and_mini_val_is_inside_val():
    assert [len(split_scenes(n)) for n in ("train", "val", "test", "mini_train", "mini_val")] == [700, 150, 150, 8, 2]
    assert set(split_scenes("mini_val")) <= set(split_scenes("val"))
    assert not set(split_scenes("train")) & set(split_scenes("val"))


def test_all_keeps_everything_and_unknown_split_is_an_input_error():
    assert scene_filter("all") is None
    assert scene_filter("mini_val") == frozenset({"scene-0103", "scene-0916"})
    assert SPLIT_NAMES[0] == "all"
    with pytest.raises(InputError, match="unknown split 'trainval'"):
        scene_filter("trainval")
    with pytest.raises(InputError, match="unknown split 'all'"):
        split_scenes("all")
