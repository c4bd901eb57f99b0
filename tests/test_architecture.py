"""Imports run one way: every module's imports (module level and inside functions, read with ``ast``)
go down the layers of ARCHITECTURE.md, tasks do not import each other, and no modules import
each other in a circle."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "vdrive_eval"

#: bottom to top; a module may import its own top-level package or module and anything in a lower
#: layer. Within a layer marked shared, members may import each other (the foundation); otherwise
#: they are siblings that must not (the tasks).
LAYERS: tuple[tuple[str, frozenset[str], bool], ...] = (
    ("foundation", frozenset({"_version", "errors", "types", "progress", "catalogue", "bootstrap", "paired",
                              "table", "score_gate", "coverage"}), True),
    ("geometry", frozenset({"geometry"}), False),
    ("io", frozenset({"io"}), False),
    ("tasks", frozenset({"openloop", "closedloop", "navsim", "nuplan"}), False),
    ("report", frozenset({"report"}), False),
    ("synth", frozenset({"synth"}), False),
    ("model", frozenset({"model"}), False),
    ("explore", frozenset({"explore"}), False),
    # the public Python API: the package itself re-exports api/ (lazily); torchmetrics wraps api.metric
    ("api", frozenset({"vdrive_eval", "api", "torchmetrics"}), True),
    ("cli", frozenset({"commands", "cli", "__main__"}), True),
)


#: arrows that break the rules today, each with the change that removes it. The tests fail on any
#: other arrow, and on an entry here that no longer exists (delete it when its fix lands).
KNOWN_UPWARD: dict[tuple[str, str], str] = {}
KNOWN_CIRCLES: dict[tuple[str, ...], str] = {}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(name: str) -> set[str]:
    """The package modules ``name`` imports anywhere in its file (a ``from X import y`` of a
    submodule ``X.y`` counts as importing ``X.y``)."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in MODULES else mod for a in node.names]
        for t in targets:
            while t and t not in MODULES and "." in t:
                t = t.rpartition(".")[0]
            if t in MODULES and t != name:
                out.add(t)
    return out


GRAPH = {name: imports_of(name) for name in MODULES}


def top(name: str) -> str:
    """``vdrive_eval.io.files`` -> ``io``; the package itself -> ``vdrive_eval``."""
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def layer_of(name: str) -> int:
    for i, (_, members, _) in enumerate(LAYERS):
        if top(name) in members:
            return i
    raise AssertionError(f"{name} is in no layer of tests/test_architecture.py (add its package to LAYERS)")


def test_every_module_has_a_layer():
    for name in MODULES:
        layer_of(name)


def test_imports_run_down_the_layers():
    wrong = []
    for a, targets in GRAPH.items():
        for b in sorted(targets):
            la, lb = layer_of(a), layer_of(b)
            if top(a) == top(b) or lb < la or (lb == la and LAYERS[la][2]):
                continue
            if (a, b) in KNOWN_UPWARD:
                continue
            what = "a sibling" if lb == la else "a higher layer"
            wrong.append(f"{a} ({LAYERS[la][0]}) imports {b}, {what} ({LAYERS[lb][0]})")
    assert not wrong, "\n".join(wrong)
    stale = [k for k in KNOWN_UPWARD if k[1] not in GRAPH.get(k[0], ())]
    assert not stale, f"fixed, remove from KNOWN_UPWARD: {stale}"


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_modules_import_each_other_in_a_circle():
    # a package's __init__ that hands its submodules' names on is not part of a circle of its own
    graph = {a: {b for b in bs if not (MODULES[b].name == "__init__.py" and a.startswith(b + "."))}
             for a, bs in GRAPH.items()}
    circles = [c for c in _cycles(graph) if tuple(c) not in KNOWN_CIRCLES]
    assert not circles, "\n".join(" <-> ".join(c) for c in circles)
    stale = [k for k in KNOWN_CIRCLES if list(k) not in _cycles(graph)]
    assert not stale, f"fixed, remove from KNOWN_CIRCLES: {stale}"


@pytest.mark.parametrize("graph, expected", [
    ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
    ({"a": {"b"}, "b": {"a"}, "c": {"a"}}, [["a", "b"]]),
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"d"}}, [["a", "b", "c"]]),
])
def test_cycle_finder(graph, expected):
    assert _cycles(graph) == expected


def test_import_reader_sees_function_level_and_relative_imports():
    # io.groundtruth imports gt_stream inside a function: it must be seen
    assert "vdrive_eval.io.groundtruth" in GRAPH["vdrive_eval.io.gt_stream"]
    assert "vdrive_eval.io.gt_stream" not in GRAPH["vdrive_eval.io.groundtruth"]
    assert "vdrive_eval.errors" in GRAPH["vdrive_eval.io.files"]
    assert layer_of("vdrive_eval.synth.world") > layer_of("vdrive_eval.openloop.evaluate") > layer_of("vdrive_eval.io")


def test_openloop_does_not_load_synth_model_or_plotting():
    """``vdrive-eval openloop`` on the default data loads no synthetic-world, model or plotting module."""
    import subprocess  # noqa: PLC0415
    import sys  # noqa: PLC0415

    code = ("import sys\nfrom vdrive_eval.cli import main\nimport vdrive_eval.commands.openloop\n"
            "from vdrive_eval.io.groundtruth import default_groundtruth_path\n"
            "from vdrive_eval.io.gt_load import load_groundtruth\n"
            "load_groundtruth(default_groundtruth_path())\n"
            "print(sorted(m for m in sys.modules if m.startswith(('vdrive_eval.synth', 'vdrive_eval.model', "
            "'torch', 'matplotlib', 'shapely'))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


#: heavy libraries a module may import at module level only inside these packages (elsewhere: inside
#: the function that needs them, or under ``if TYPE_CHECKING``), so that the CLI, the metric core and
#: the readers load without them (tests/model/test_torch_stays_out.py checks torch at run time)
HEAVY_AT_MODULE_LEVEL = {"torch": {"model", "torchmetrics"}, "torchmetrics": {"torchmetrics"},
                         "matplotlib": {"synth", "report"}, "shapely": {"synth", "report"},
                         "pandas": {"report"}, "cv2": set()}


def _module_level_imports(path: Path) -> set[str]:
    out: set[str] = set()
    tree = ast.parse(path.read_text(encoding="utf-8"))
    nodes: list[ast.stmt] = list(tree.body)
    while nodes:
        node = nodes.pop()
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        if isinstance(node, (ast.If, ast.Try)):
            nodes += node.body + node.orelse + getattr(node, "finalbody", []) + \
                [s for h in getattr(node, "handlers", []) for s in h.body]
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module.split(".")[0])
    return out


def test_heavy_libraries_load_only_where_they_are_needed():
    wrong = [f"{name} imports {lib} at module level (allowed in: {sorted(HEAVY_AT_MODULE_LEVEL[lib]) or 'none'})"
             for name, path in MODULES.items() for lib in sorted(_module_level_imports(path) & set(HEAVY_AT_MODULE_LEVEL))
             if top(name) not in HEAVY_AT_MODULE_LEVEL[lib]]
    assert not wrong, "\n".join(wrong)


#: the ground-truth modules (ARCHITECTURE.md, io): one job each, and which of the others each may import
GT_MODULES: dict[str, set[str]] = {
    "vdrive_eval.io.gt_model": set(),  # the data model: reads no file
    "vdrive_eval.io.gt_fields": {"vdrive_eval.io.gt_model"},  # the field checks both readers share
    "vdrive_eval.io.gt_json": {"vdrive_eval.io.gt_model", "vdrive_eval.io.gt_fields"},  # the JSON reader
    "vdrive_eval.io.gt_npz_records": {"vdrive_eval.io.gt_model", "vdrive_eval.io.gt_fields"},  # its members' text
    "vdrive_eval.io.gt_npz": {"vdrive_eval.io.gt_model", "vdrive_eval.io.gt_fields",
                              "vdrive_eval.io.gt_npz_records"},  # the compact form
    "vdrive_eval.io.groundtruth": {"vdrive_eval.io.gt_model", "vdrive_eval.io.gt_fields", "vdrive_eval.io.gt_json",
                                   "vdrive_eval.io.gt_npz"},  # the one import path
}
#: every public name of vdrive_eval.io.groundtruth before it was split (issue 30): still importable from it
GT_PUBLIC = ("EGO_STATUS_KEYS", "GT_FORMAT", "GT_VERSION", "GT_VERSIONS", "GroundTruth", "LANE_KINDS", "MapLane",
             "MapText", "SampleMap", "check_ego_fields", "default_groundtruth_path", "ego_status_available",
             "groundtruth_from_dict", "load_groundtruth_npz", "parse_sample_map", "record_map",
             "save_groundtruth_npz", "shared_strings")


def test_the_ground_truth_modules_have_one_job_each():
    readers = set(GT_MODULES) | {"vdrive_eval.io.gt_load", "vdrive_eval.io.gt_stream"}
    for name, allowed in GT_MODULES.items():
        among = GRAPH[name] & readers
        assert among <= allowed, f"{name} imports {sorted(among - allowed)}"
        n = len(MODULES[name].read_text(encoding="utf-8").splitlines())
        assert n <= 400, f"{name} has {n} lines (one job per module, each under ~400)"
    assert "vdrive_eval.io.files" not in GRAPH["vdrive_eval.io.gt_model"]  # the data model reads nothing
    assert "vdrive_eval.io.gt_npz" not in GRAPH["vdrive_eval.io.gt_json"]


def test_groundtruth_is_the_import_path_of_every_former_name():
    import vdrive_eval.io.groundtruth as facade  # noqa: PLC0415

    tree = ast.parse(MODULES["vdrive_eval.io.groundtruth"].read_text(encoding="utf-8"))
    defined = [n for n in tree.body if not isinstance(n, (ast.Import, ast.ImportFrom, ast.Expr))]
    assert [ast.unparse(n.targets[0]) for n in defined if isinstance(n, ast.Assign)] == ["__all__"] == \
        [getattr(n, "name", None) or ast.unparse(n.targets[0]) for n in defined]  # it only hands names on
    assert set(GT_PUBLIC) <= set(facade.__all__)
    for name in facade.__all__:
        obj = getattr(facade, name)
        home = getattr(obj, "__module__", None)
        assert home is None or home in GT_MODULES or not callable(obj), (name, home)


def test_architecture_md_names_the_ground_truth_modules():
    text = (PACKAGE.parent / "ARCHITECTURE.md").read_text(encoding="utf-8")
    for name in GT_MODULES:
        assert f"`{name.rsplit('.', 1)[1]}.py`" in text, name
