"""``refine.command_source``: the refinement head sees the VLA's command (default) or the sample's
driving command, the route input the ego-status MLP and the nuScenes planners take.

* The config checks the value and refuses ``navigation`` for a head that does not see the command.
* With ``navigation``, the sample's command is an input: changing it moves the predictions, and the
  head is the one trained on it (the same run predicts the same with the same commands); every other
  future field is still junk-proof.
* With the default, the sample's command is a target only: changing it moves nothing.
"""

from __future__ import annotations

import numpy as np
import pytest

from vdrive_eval.errors import InputError

torch = pytest.importorskip("torch")

from vdrive_eval.model import pipeline  # noqa: E402
from vdrive_eval.model.data import random_model_data  # noqa: E402

from tests.model.test_no_leaks import _junk_future  # noqa: E402

NAV = {"refine": {"command_source": "navigation", "model": {"command": True}}}


def test_packaged_small_nav_differs_from_small_in_the_command_source_only():
    small, nav = pipeline.load_config("small"), pipeline.load_config("small_nav")
    assert nav["refine"]["command_source"] == "navigation" and small["refine"]["command_source"] == "vla"
    nav_refine = dict(nav["refine"], command_source="vla")
    assert {k: v for k, v in nav.items() if k not in ("name", "refine")} == \
        {k: v for k, v in small.items() if k not in ("name", "refine")}
    assert nav_refine == small["refine"]


def test_config_refuses_an_unknown_source_and_a_head_without_the_command():
    with pytest.raises(InputError, match="refine.command_source' is 'route': expected vla, navigation"):
        pipeline.load_config("tiny", {"refine": {"command_source": "route"}})
    with pytest.raises(InputError, match="'refine.model.command' is false"):
        pipeline.load_config("tiny", {"refine": {"command_source": "navigation", "model": {"command": False}}})


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    torch.set_num_threads(1)
    out = {}
    for name, over in (("vla", {"refine": {"model": {"command": True}}}), ("navigation", NAV)):
        folder = tmp_path_factory.mktemp("nav") / name
        pipeline.train(pipeline.load_config("tiny", over), random_model_data(48), folder, device="cpu", progress=False)
        out[name] = pipeline.load_run(folder)
    return out


def _flipped_commands(data):
    data.command = (data.command + 1) % 3
    return data


def test_navigation_head_reads_the_samples_command(runs):
    base = pipeline.predict(runs["navigation"], random_model_data(12, seed=1))
    assert pipeline.predict(runs["navigation"], random_model_data(12, seed=1)) == base
    flipped = pipeline.predict(runs["navigation"], _flipped_commands(random_model_data(12, seed=1)))
    moved = [t for t in base if base[t]["trajectory"] != flipped[t]["trajectory"]]
    assert len(moved) == len(base), moved
    # the reported command stays the VLA's prediction, whatever the head was given
    assert all(base[t]["command"] == flipped[t]["command"] for t in base)


def test_navigation_head_ignores_every_other_future_field(runs):
    base = pipeline.predict(runs["navigation"], random_model_data(12, seed=1))
    junk = _junk_future(random_model_data(12, seed=1))
    junk.command = random_model_data(12, seed=1).command  # the route input, kept
    assert pipeline.predict(runs["navigation"], junk) == base


def test_default_head_ignores_the_samples_command(runs):
    base = pipeline.predict(runs["vla"], random_model_data(12, seed=1))
    assert pipeline.predict(runs["vla"], _flipped_commands(random_model_data(12, seed=1))) == base
    assert np.any(random_model_data(12, seed=1).command != _flipped_commands(random_model_data(12, seed=1)).command)
