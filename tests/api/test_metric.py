"""``OpenLoopMetric`` equals the command line on the same predictions, in any batch size and order,
with duplicates counted once; bad updates raise the command line's messages and change nothing."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vdrive_eval as ve
from tests.api.helpers import STORED, assert_close, cli_error, cli_json, without_origin
from tests.conftest import REPO
from vdrive_eval.openloop.protocol import protocol_labels

LABELS = protocol_labels()
BATCHES = (1, 7, 64, None)  # None: every sample in one update


@pytest.fixture(scope="module")
def gt():
    return ve.load_groundtruth()


@pytest.fixture(scope="module")
def preds():
    return {rel: ve.load_predictions(REPO / rel) for rel in STORED}


def _stream(metric, p, batch, seed, to=lambda a: a):
    """Feed ``p`` to ``metric`` in shuffled order, ``batch`` samples per update."""
    order = np.random.default_rng(seed).permutation(len(p))
    step = batch or len(p)
    for a in range(0, len(order), step):
        rows = order[a:a + step]
        metric.update([str(t) for t in p.tokens[rows]], to(p.trajectory[rows]))
    return metric


@pytest.mark.parametrize("batch", BATCHES, ids=lambda b: f"batch{b or 'all'}")
@pytest.mark.parametrize("label", LABELS)
def test_streamed_equals_the_cli(label, batch, gt, preds):
    rel = STORED[0]
    metric = _stream(ve.OpenLoopMetric(gt, label), preds[rel], batch, seed=len(LABELS) * (batch or 0) + LABELS.index(label))
    assert len(metric) == 311
    result = metric.compute()
    cli = cli_json(rel, label)
    assert_close(without_origin(result.summary), without_origin(cli))
    assert result.summary["method"] == "OpenLoopMetric" and result.summary["predictions"] == "OpenLoopMetric"
    assert result.metrics == cli["metrics"]  # bit for bit: the same evaluation of the same numbers


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_second_planner_in_other_orders(seed, gt, preds):
    rel = STORED[1]
    result = _stream(ve.OpenLoopMetric(gt, method="mlp"), preds[rel], 7, seed).compute()
    assert_close(without_origin(result.summary), without_origin(cli_json(rel, "vdrive")))
    assert result.summary["method"] == "mlp"


def test_headings_are_used_as_in_a_file(gt):
    """predictions/ground_truth.json carries headings: the metric given them equals the command line."""
    p = ve.load_predictions(REPO / "predictions" / "ground_truth.json")
    assert not np.isnan(p.heading).any()
    for label in ("vdrive", "uniad"):
        metric = ve.OpenLoopMetric(gt, label)
        for a in range(0, len(p), 50):
            metric.update(list(p.tokens[a:a + 50]), p.trajectory[a:a + 50], p.heading[a:a + 50])
        assert_close(without_origin(metric.compute().summary), without_origin(cli_json("predictions/ground_truth.json", label)))


def test_lidar_top_trajectories_are_converted_as_a_file_is(gt, preds, tmp_path):
    p = preds[STORED[1]]
    raw = {"format": "vdrive-eval/predictions", "version": 1, "frame": "lidar_top",
           "predictions": {str(t): {"trajectory": tr.tolist()} for t, tr in zip(p.tokens, p.trajectory)}}
    path = tmp_path / "lidar.json"
    path.write_text(json.dumps(raw))
    metric = ve.OpenLoopMetric(gt, frame="lidar_top")
    metric.update(list(p.tokens), p.trajectory)
    summary = metric.compute().summary
    from click.testing import CliRunner  # noqa: PLC0415
    from vdrive_eval.cli import main  # noqa: PLC0415

    r = CliRunner().invoke(main, ["openloop", str(path), "--format", "json"])
    assert r.exit_code == 0, r.output
    cli = json.loads(r.stdout)
    assert_close(without_origin(summary), without_origin(cli))
    assert summary["metrics"] != cli_json(STORED[1], "vdrive")["metrics"]  # the frame mattered


def test_allow_missing_equals_the_cli_on_the_same_subset(gt, preds, tmp_path):
    p = preds[STORED[0]]
    rows = np.arange(0, len(p), 3)
    path = tmp_path / "subset.json"
    path.write_text(json.dumps({str(p.tokens[i]): p.trajectory[i].tolist() for i in rows}))
    metric = ve.OpenLoopMetric(gt, allow_missing=True)
    metric.update([str(t) for t in p.tokens[rows]], p.trajectory[rows])
    from click.testing import CliRunner  # noqa: PLC0415
    from vdrive_eval.cli import main  # noqa: PLC0415

    r = CliRunner().invoke(main, ["openloop", str(path), "--allow-missing", "--format", "json"])
    assert r.exit_code == 0, r.output
    summary = metric.compute().summary
    assert_close(without_origin(summary), without_origin(json.loads(r.stdout)))
    assert summary["excluded"]["missing_prediction"] == 311 - len(rows)


def test_missing_samples_raise_the_cli_message(gt, preds, tmp_path):
    p = preds[STORED[0]]
    path = tmp_path / "part.json"
    path.write_text(json.dumps({str(t): tr.tolist() for t, tr in zip(p.tokens[5:], p.trajectory[5:])}))
    metric = ve.OpenLoopMetric(gt)
    metric.update(list(p.tokens[5:]), p.trajectory[5:])
    with pytest.raises(ve.VdriveEvalError) as exc:
        metric.compute()
    assert _tail(str(exc.value)) == _tail(cli_error(["openloop", str(path)]))
    assert "5 of 311 ground-truth samples have no prediction" in str(exc.value)


def test_duplicates_count_once(gt, preds):
    """DistributedSampler-style repeats, exact or a GPU's last bits apart, are one prediction (the first)."""
    p = preds[STORED[0]]
    tokens = list(p.tokens)
    metric = ve.OpenLoopMetric(gt)
    metric.update(tokens, p.trajectory)
    metric.update(tokens[:10] + tokens[:3], np.concatenate([p.trajectory[:10], p.trajectory[:3] + 4e-4]))
    assert len(metric) == 311
    assert_close(without_origin(metric.compute().summary), without_origin(cli_json(STORED[0], "vdrive")))


def test_a_conflicting_duplicate_is_refused_and_changes_nothing(gt, preds):
    p = preds[STORED[0]]
    metric = ve.OpenLoopMetric(gt)
    metric.update(list(p.tokens[:100]), p.trajectory[:100])
    before = metric.predictions()
    moved = p.trajectory[95:105].copy()
    moved[2, 3, 1] += 0.5  # sample 97, held since update 1
    with pytest.raises(ve.VdriveEvalError) as exc:
        metric.update(list(p.tokens[95:105]), moved)
    msg = str(exc.value)
    assert msg.startswith(f"OpenLoopMetric: prediction '{p.tokens[97]}': field 'trajectory': two different trajectories")
    assert "by up to 0.5 m" in msg and "update 2" in msg and "update 1" in msg
    after = metric.predictions()
    assert len(metric) == 100 and list(after.tokens) == list(before.tokens)
    assert np.array_equal(after.trajectory, before.trajectory)
    # within one update too
    with pytest.raises(ve.VdriveEvalError, match="two different trajectories"):
        metric.update([str(p.tokens[200])] * 2, np.stack([p.trajectory[200], p.trajectory[200] + 0.01]))
    assert len(metric) == 100
    # the same update without the conflict goes through
    metric.update(list(p.tokens[100:]), p.trajectory[100:])
    assert_close(without_origin(metric.compute().summary), without_origin(cli_json(STORED[0], "vdrive")))


def test_a_heading_given_once_and_not_again_is_a_conflict(gt, preds):
    p = preds[STORED[0]]
    metric = ve.OpenLoopMetric(gt)
    metric.update(list(p.tokens[:2]), p.trajectory[:2], np.zeros((2, 6)))
    with pytest.raises(ve.VdriveEvalError, match="field 'heading': two different predictions"):
        metric.update(list(p.tokens[:1]), p.trajectory[:1])
    with pytest.raises(ve.VdriveEvalError, match="two different headings"):
        metric.update(list(p.tokens[:1]), p.trajectory[:1], np.full((1, 6), 0.1))
    metric.update(list(p.tokens[:1]), p.trajectory[:1], np.full((1, 6), 1e-4))  # within the tolerance
    assert len(metric) == 2


@settings(max_examples=12, deadline=None)
@given(cuts=st.lists(st.integers(0, 311), max_size=12), seed=st.integers(0, 2**16),
       dup=st.lists(st.integers(0, 310), max_size=20))
def test_any_batching_order_and_padding_gives_the_same_summary(cuts, seed, dup):
    gt = _GT.get("gt") or _GT.setdefault("gt", ve.load_groundtruth())
    p = _GT.get("p") or _GT.setdefault("p", ve.load_predictions(REPO / STORED[0]))
    expected = _GT.get("e") or _GT.setdefault("e", ve.evaluate(gt, p).summary)
    order = np.concatenate([np.random.default_rng(seed).permutation(len(p)), np.asarray(dup, dtype=np.int64)])
    bounds = sorted({0, len(order), *[min(c, len(order)) for c in cuts]})
    metric = ve.OpenLoopMetric(gt)
    for a, b in zip(bounds, bounds[1:]):
        rows = order[a:b]
        metric.update([str(t) for t in p.tokens[rows]], p.trajectory[rows])
    got = metric.compute().summary
    assert len(metric) == 311 and without_origin(got) == without_origin(expected)


_GT: dict = {}


def test_reset_and_an_empty_compute(gt, preds):
    p = preds[STORED[0]]
    metric = ve.OpenLoopMetric(gt)
    with pytest.raises(ve.VdriveEvalError, match="holds no predictions: call update"):
        metric.compute()
    metric.update(list(p.tokens), p.trajectory)
    assert len(metric) == 311
    metric.reset()
    assert len(metric) == 0
    with pytest.raises(ve.VdriveEvalError, match="holds no predictions"):
        metric.compute()
    metric.update(list(p.tokens), p.trajectory[:, ::-1].copy())  # another epoch's predictions: no conflict after reset
    assert len(metric) == 311


def test_per_sample_and_predictions(gt, preds):
    p = preds[STORED[1]]
    metric = _stream(ve.OpenLoopMetric(gt), p, 64, seed=5)
    table = metric.per_sample()
    assert table.equals(ve.evaluate(gt, p).per_sample)
    again = metric.predictions()
    assert sorted(again.tokens) == sorted(p.tokens)
    got = ve.compare(gt, p, again, n_bootstrap=10, n_permutations=10)
    assert got["metrics"]["l2_avg_m"]["diff_b_minus_a"] == 0.0


def test_the_metric_copies_what_it_is_given(gt, preds):
    p = preds[STORED[1]]
    buf = p.trajectory.copy()
    metric = ve.OpenLoopMetric(gt)
    metric.update(list(p.tokens), buf)
    buf[:] = 0.0  # a caller reusing its buffer
    assert metric.compute().metrics == cli_json(STORED[1], "vdrive")["metrics"]


# ----------------------------------------------------------------------------- torch tensors


def test_torch_tensors_of_every_float_dtype(gt, preds):
    torch = pytest.importorskip("torch")
    p = preds[STORED[0]]
    cli = cli_json(STORED[0], "vdrive")
    m64 = _stream(ve.OpenLoopMetric(gt), p, 64, 1, to=lambda a: torch.tensor(a, requires_grad=True))
    assert m64.compute().metrics == cli["metrics"]
    # a non-contiguous view
    m_view = _stream(ve.OpenLoopMetric(gt), p, 64, 2,
                     to=lambda a: torch.tensor(np.ascontiguousarray(a.transpose(0, 2, 1))).transpose(1, 2))
    assert m_view.compute().metrics == cli["metrics"]
    for dtype in (torch.float32, torch.float16, torch.bfloat16):
        rounded = torch.tensor(p.trajectory).to(dtype)
        metric = _stream(ve.OpenLoopMetric(gt), p, 64, 3, to=lambda a, d=dtype: torch.tensor(a).to(d))
        exact = ve.evaluate(gt, {str(t): r.tolist() for t, r in zip(p.tokens, rounded.to(torch.float64).numpy())})
        assert metric.compute().metrics == exact.metrics, dtype
    assert "torch" in __import__("sys").modules


def test_a_tensor_of_booleans_or_complex_numbers_is_refused(gt, preds):
    torch = pytest.importorskip("torch")
    p = preds[STORED[0]]
    metric = ve.OpenLoopMetric(gt)
    tok = [str(p.tokens[0])]
    with pytest.raises(ve.VdriveEvalError) as exc:
        metric.update(tok, torch.zeros(1, 6, 2, dtype=torch.bool))
    assert str(exc.value) == f"OpenLoopMetric: prediction '{tok[0]}': field 'trajectory': is an array of booleans where numbers belong"
    with pytest.raises(ve.VdriveEvalError, match="complex numbers where real numbers belong"):
        metric.update(tok, torch.zeros(1, 6, 2, dtype=torch.complex64))
    with pytest.raises(ve.VdriveEvalError, match="cannot be read as numbers"):
        metric.update(tok, torch.zeros(1, 6, 2, device="meta"))
    assert len(metric) == 0


# ----------------------------------------------------------------------------- bad input, as the CLI says it


def _tail(message: str) -> str:
    """A message without its first part (the file for the command line, ``OpenLoopMetric`` for the API)."""
    return message.split(": ", 1)[1]


def _file_case(tmp_path, tokens, traj, heading=False):
    """A predictions file holding exactly these rows (a trajectory each, and a zero heading with
    ``heading``), and the CLI's message for it."""
    path = tmp_path / "bad.json"
    recs = {t: {"trajectory": np.asarray(r).tolist()} for t, r in zip(tokens, traj)}
    for t in recs if heading else ():
        recs[t]["heading"] = [0.0] * 6
    path.write_text(json.dumps({"format": "vdrive-eval/predictions", "version": 1, "frame": "ego", "predictions": recs}))
    return cli_error(["openloop", str(path)])


def _nan(t):
    t[1, 2, 0] = np.nan
    return t


def _inf(t):
    t[0, 5, 1] = -np.inf
    return t


def _huge(t):
    t[1, 0, 0] = 3e7
    return t


FILE_CASES = {
    "huge": lambda t: _huge(t),
    "five-steps": lambda t: t[:, :5],
    "seven-steps": lambda t: np.concatenate([t, t[:, :1]], axis=1),
    "three-columns": lambda t: np.concatenate([t, t[..., :1]], axis=2),
}


@pytest.mark.parametrize("case", sorted(FILE_CASES))
def test_bad_trajectories_raise_the_cli_message(case, gt, preds, tmp_path):
    p = preds[STORED[0]]
    tokens = [str(t) for t in p.tokens[:3]]
    bad = FILE_CASES[case](p.trajectory[:3].copy())
    metric = ve.OpenLoopMetric(gt)
    metric.update([str(p.tokens[10])], p.trajectory[10:11])
    for heading in (False, True):
        if case == "huge" and not heading:
            # a file of plain records is read on a fast path that checks only |x| < 2**63 (left as it is; the
            # metric refuses what a file with headings is refused for)
            continue
        with pytest.raises(ve.VdriveEvalError) as exc:
            metric.update(tokens, bad, np.zeros((3, 6)) if heading else None)
        assert str(exc.value).startswith("OpenLoopMetric: prediction '")
        assert _tail(str(exc.value)) == _tail(_file_case(tmp_path, tokens, bad, heading))
        assert len(metric) == 1 and list(metric.predictions().tokens) == [str(p.tokens[10])]


def test_an_unknown_token_raises_the_cli_message(gt, preds, tmp_path):
    p = preds[STORED[0]]
    tokens = [str(p.tokens[0]), "not-a-sample"]
    metric = ve.OpenLoopMetric(gt)
    with pytest.raises(ve.VdriveEvalError) as exc:
        metric.update(tokens, p.trajectory[:2])
    assert _tail(str(exc.value)) == _tail(_file_case(tmp_path, tokens, p.trajectory[:2]))
    assert "1 token(s) are not in the ground truth" in str(exc.value) and len(metric) == 0


BATCH_CASES = {
    "one-string": (lambda t: "abc", None, "expected a sequence of sample tokens, got one string"),
    "integer-tokens": (lambda t: [1, 2, 3], None, "holds int '1' where a sample token (str) belongs"),
    "token-dict": (lambda t: {"a": 1}, None, "expected a list of sample tokens (str), got dict"),
    "fewer-rows": (lambda t: t, lambda a: a[:2], "field 'trajectories': has shape (2, 6, 2), expected (3, 6, 2): one trajectory per token"),
    # a JSON file holds neither (NaN / Infinity are refused while parsing, null is "contains NaN (null)"):
    # the predictions reader's message for an in-memory NaN
    "nan": (lambda t: t, _nan, "field 'trajectory': contains NaN or infinite numbers"),
    "infinity": (lambda t: t, _inf, "field 'trajectory': contains NaN or infinite numbers"),
    "strings": (lambda t: t, lambda a: a.astype(str), "field 'trajectory': is an array of <U32 where numbers belong"),
    "a-set": (lambda t: t, lambda a: set(), "expected a numpy array, a torch tensor or nested lists of numbers, got set"),
    "nested-with-none": (lambda t: t, lambda a: [[[None, 1.0]] * 6] * 3, "contains NaN (null) where a number belongs"),
}


@pytest.mark.parametrize("case", sorted(BATCH_CASES))
def test_bad_batches_are_refused_by_name(case, gt, preds):
    p = preds[STORED[0]]
    tok_of, traj_of, expected = BATCH_CASES[case]
    metric = ve.OpenLoopMetric(gt)
    tokens = tok_of([str(t) for t in p.tokens[:3]])
    traj = p.trajectory[:3] if traj_of is None else traj_of(p.trajectory[:3].copy())
    with pytest.raises(ve.VdriveEvalError) as exc:
        metric.update(tokens, traj)
    assert expected in str(exc.value) and str(exc.value).startswith("OpenLoopMetric: ")
    assert len(metric) == 0


def test_bad_headings_are_refused(gt, preds):
    p = preds[STORED[0]]
    tokens = [str(t) for t in p.tokens[:3]]
    metric = ve.OpenLoopMetric(gt)
    head = np.zeros((3, 6))
    head[2, 1] = np.nan
    with pytest.raises(ve.VdriveEvalError) as exc:
        metric.update(tokens, p.trajectory[:3], head)
    assert str(exc.value) == f"OpenLoopMetric: prediction '{tokens[2]}': field 'heading': contains NaN or infinite numbers"
    with pytest.raises(ve.VdriveEvalError, match=r"field 'heading': has shape \(5,\), expected \(6,\)"):
        metric.update(tokens, p.trajectory[:3], np.zeros((3, 5)))
    with pytest.raises(ve.VdriveEvalError, match=r"field 'headings': has shape \(2, 6\), expected \(3, 6\)"):
        metric.update(tokens, p.trajectory[:3], np.zeros((2, 6)))
    assert len(metric) == 0


def test_bad_construction_is_refused(gt):
    with pytest.raises(ve.VdriveEvalError, match="unknown protocol 'vdriv'"):
        ve.OpenLoopMetric(gt, "vdriv")
    with pytest.raises(ve.VdriveEvalError, match="unknown frame 'lidar'"):
        ve.OpenLoopMetric(gt, frame="lidar")
    with pytest.raises(ve.VdriveEvalError, match="duplicate_tolerance"):
        ve.OpenLoopMetric(gt, duplicate_tolerance=float("nan"))
    with pytest.raises(ve.VdriveEvalError, match="order is"):
        ve.OpenLoopMetric(ve.load_predictions(REPO / STORED[0]))


@pytest.mark.parametrize("batch", (1, 3, None), ids=lambda b: f"batch{b or 'all'}")
def test_pdm_protocol_streamed_equals_evaluate(batch):
    """pdms-nuscenes on the hand-built PDM road (tests/openloop/pdm_world.py, in memory: agents in the
    ego's lane, so that NC, TTC and EP take several values): the streamed metric equals ``evaluate``."""
    from tests.openloop import pdm_world as w  # noqa: PLC0415

    samples = [w.sample(f"s{i}", w.straight(6.0 + i), [w.car(20.0 + 4 * i, 0.0)] if i % 2 else [],
                        scene=f"scene-{i // 3:04d}") for i in range(7)]
    gt = w.gt_of(samples)
    plans = {f"s{i}": [[x, y + 0.3 * (i % 3)] for x, y, _ in w.straight(5.5 + 1.2 * i)] for i in range(7)}
    preds = ve.load_predictions({"format": "vdrive-eval/predictions", "version": 1, "method": "t", "frame": "ego",
                                 "predictions": {k: {"trajectory": v} for k, v in plans.items()}}, horizon=6)
    expected = ve.evaluate(gt, preds, "pdms-nuscenes")
    assert 0.0 < expected.metrics["pdms"] < 1.0  # a case that scores neither all nor nothing
    result = _stream(ve.OpenLoopMetric(gt, "pdms-nuscenes"), preds, batch, seed=batch or 0).compute()
    assert_close(without_origin(result.summary), without_origin(expected.summary))
    assert result.metrics == expected.metrics



# ----------------------------------------------------------------------------- the plausibility check's fast path

from vdrive_eval.api.metric import _plausible  # noqa: E402
from vdrive_eval.io.files import MAX_ABS_VALUE  # noqa: E402


def _elementwise(values: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(values)) and np.all(np.abs(values) <= MAX_ABS_VALUE))


@pytest.mark.parametrize("fill, expected", [
    (0.0, True), (MAX_ABS_VALUE, True), (-MAX_ABS_VALUE, True), (0.9 * MAX_ABS_VALUE, True),
    (np.nextafter(MAX_ABS_VALUE, np.inf), False), (-np.inf, False), (np.nan, False), (1e200, False)])
def test_plausible_at_the_bound(fill, expected):
    """Every value at the bound (far past the dot product's fast threshold) passes; one ulp over, or a
    NaN, fails, in a batch of 64 and as the only odd value of an otherwise small batch."""
    assert _plausible(np.full((64, 6, 2), fill)) is expected
    one = np.zeros((3, 6, 2))
    one[2, 5, 1] = fill
    assert _plausible(one) is expected


@given(st.lists(st.sampled_from([0.0, 1.5, -40.0, MAX_ABS_VALUE / 2, MAX_ABS_VALUE, -MAX_ABS_VALUE,
                                 np.nextafter(MAX_ABS_VALUE, np.inf), 3e7, np.inf, np.nan]), min_size=1, max_size=24))
@settings(max_examples=300)
def test_plausible_equals_the_elementwise_check(values):
    arr = np.asarray(values, dtype=np.float64)
    assert _plausible(arr) == _elementwise(arr)
