"""Structural measurements of the library packages ``mvbench``, ``calib`` and ``distill``.

Every ``.py`` file under the packages is read with :mod:`ast`; nothing is imported.

1. Import cycles. An edge per import of one library module by another: ``import x.y``, ``from x
   import y`` (``x.y`` when that is a module, else ``x``), relative imports, and ``__import__`` /
   ``importlib.import_module`` of a literal or of an f-string over a ``for`` loop's literal tuple.
   Parent packages, which Python also runs, are not edges. An import is *module* level,
   *deferred* (inside a function) or *typing* (under ``if TYPE_CHECKING:``). Strongly connected
   components of two or more modules (Tarjan) are listed without and with the typing imports. A
   cycle is the CLI's command registration when it breaks once the module-level imports between
   ``mvbench.cli`` modules of an app the importer registers on (``from mvbench.cli import app``
   with ``@app.command``, or ``.add_typer``) are removed.
2. Functions with more than 8 parameters (``*args``, ``**kwargs`` and keyword-only ones count 1
   each, a leading ``self``/``cls`` none), apart for the kernels and lens core: :data:`CORE`, any
   path containing ``_kernels``, and ``mvbench/cli/`` (Typer commands take options as parameters).
3. The lines of each ``mvbench/cli/*.py``, those over 160 flagged.
4. Infrastructure owners, as files: importing ``hashlib``; moving files outside ``mvbench/_atomic.py``
   (``os.replace(``/``os.rename(``, or ``X.replace(Y)``/``X.rename(Y)`` with one positional argument,
   no keyword and X no string literal: ``str.replace`` takes two); constructing a
   ``rich.progress.Progress`` outside ``mvbench/cli/``; calling ``cv2.VideoCapture``; calling
   ``tomllib``/``tomli`` ``.load``/``.loads``; "invalid TOML" in a string. Also the numba option
   dicts: module-level assignments of a dict literal or ``dict(...)`` with a ``cache``/``nogil`` key.
   Files in :data:`STANDALONE` (scripts that must run without mvbench) are not counted, and listed.
5. The structure targets, each ``met`` or ``not met``.

Usage: ``python tools/structure_report.py [--root PATH] [--packages A,B] [--json] [--check]``: exits
0 (it measures), or with ``--check`` 1 when a target is not met.
"""

from __future__ import annotations

import argparse
import functools
import ast
import json
import sys
from itertools import product
from pathlib import Path
from typing import NamedTuple

PACKAGES = ("mvbench", "calib", "distill")
CLI = "mvbench.cli"
MAX_PARAMS = 8
CLI_MAX_LINES = 160
#: files that run without mvbench (so cannot use its infrastructure), with the reason: not counted
#: as infrastructure owners, listed apart
STANDALONE = {
    "distill/convert_mhr.py": "runs without mvbench, in the official MHR stack's Python 3.12 "
    "environment (mvbench's own call stages its output through _atomic)"
}
#: the kernels and lens core, besides any path containing ``_kernels`` and the CLI package
CORE = (
    "mvbench/lens.py",
    "mvbench/_eig4.py",
    "mvbench/metrics/_horn.py",
    "mvbench/metrics/_counts.py",
    "mvbench/_packing.py",
)


class Import(NamedTuple):
    source: str
    target: str
    kind: str  # "module", "deferred" or "typing"
    line: int
    registers: bool  # it brings in a name the importer registers commands on


class Wide(NamedTuple):
    module: str
    qualname: str
    params: int
    core: bool

    def __str__(self) -> str:
        return f"{self.module}:{self.qualname} ({self.params})"


def library_files(root: Path, packages=PACKAGES) -> dict[str, Path]:
    """Dotted module name to file, for every ``.py`` under ``root/<package>`` (``__init__``: the package)."""
    found = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def _parse(path: Path) -> ast.Module:
    """The file's syntax tree, parsed once per measurement (the trees are only read)."""
    st = path.stat()
    return _parse_cached(str(path), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=None)
def _parse_cached(path: str, mtime_ns: int, size: int) -> ast.Module:
    return ast.parse(Path(path).read_text(encoding="utf-8"), filename=path)


def _strings(node: ast.expr, loops: dict[str, list[str]]) -> list[str]:
    """The strings an expression can be: a literal, a loop variable over literals, or an f-string of those."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, ast.Name):
        return loops.get(node.id, [])
    if isinstance(node, ast.FormattedValue):
        return _strings(node.value, loops)
    if isinstance(node, ast.JoinedStr):
        return ["".join(p) for p in product(*(_strings(v, loops) for v in node.values))]
    return []


class _ImportVisitor(ast.NodeVisitor):
    def __init__(self, module: str, is_package: bool, known: set[str], registrars: set[str]):
        self.module, self.known, self.registrars, self.found = module, known, registrars, []
        self.package = module if is_package else module.rpartition(".")[0]
        self.depth, self.typing, self.loops = 0, False, {}

    def _resolve(self, dotted: str) -> str | None:
        """The longest prefix of ``dotted`` that is a library module."""
        parts = dotted.split(".")
        prefixes = (".".join(parts[:n]) for n in range(len(parts), 0, -1))
        return next((p for p in prefixes if p in self.known), None)

    def _add(self, targets: list, line: int, names=None) -> None:
        kind = "typing" if self.typing else "deferred" if self.depth else "module"
        names = names or [None] * len(targets)
        for target in dict.fromkeys(targets):  # one import per distinct module a statement names
            if target and target != self.module:
                registers = any(t == target and n in self.registrars for t, n in zip(targets, names))
                self.found.append(Import(self.module, target, kind, line, registers))

    def visit_Import(self, node: ast.Import) -> None:
        self._add([self._resolve(a.name) for a in node.names], node.lineno)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        base = node.module or ""
        if node.level:
            parts = self.package.split(".")
            base = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))
        targets = [
            f"{base}.{a.name}" if f"{base}.{a.name}" in self.known else self._resolve(base)
            for a in node.names
        ]
        self._add(targets, node.lineno, [a.asname or a.name for a in node.names])

    def visit_FunctionDef(self, node) -> None:
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_AsyncFunctionDef = visit_Lambda = visit_FunctionDef

    def visit_If(self, node: ast.If) -> None:
        test = node.test
        if getattr(test, "id", getattr(test, "attr", None)) != "TYPE_CHECKING":
            return self.generic_visit(node)
        saved, self.typing = self.typing, True
        for child in node.body:
            self.visit(child)
        self.typing = saved
        for child in node.orelse:
            self.visit(child)

    def visit_For(self, node: ast.For) -> None:
        if isinstance(node.target, ast.Name) and isinstance(node.iter, (ast.Tuple, ast.List)):
            self.loops[node.target.id] = [s for e in node.iter.elts for s in _strings(e, {})]
        self.generic_visit(node)
        self.loops.pop(getattr(node.target, "id", None), None)

    def visit_Call(self, node: ast.Call) -> None:
        if ast.unparse(node.func) in ("__import__", "importlib.import_module") and node.args:
            self._add([self._resolve(s) for s in _strings(node.args[0], self.loops)], node.lineno)
        self.generic_visit(node)


def find_imports(root: Path, packages=PACKAGES) -> list[Import]:
    """Every import of one library module by another, in file and line order."""
    files = library_files(root, packages)
    found = []
    for module, path in files.items():
        tree = _parse(path)
        registrars = {
            n.value.id
            for n in ast.walk(tree)
            if isinstance(n, ast.Attribute)
            and n.attr in ("command", "add_typer")
            and isinstance(n.value, ast.Name)
        }
        visitor = _ImportVisitor(module, path.name == "__init__.py", set(files), registrars)
        visitor.visit(tree)
        found += visitor.found
    return found


def import_graph(imports: list[Import], kinds=("module", "deferred"), drop=frozenset()) -> dict[str, set]:
    """Module to the modules it imports through imports of ``kinds``, less the ``(source, target)`` in
    ``drop``."""
    graph: dict[str, set[str]] = {}
    for imp in imports:
        if imp.kind in kinds and (imp.source, imp.target) not in drop:
            graph.setdefault(imp.source, set()).add(imp.target)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of two or more modules (Tarjan's algorithm, iterative), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack, on_stack, found = [], set(), []

    def enter(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        return node, iter(sorted(graph.get(node, ())))

    for start in sorted(graph):
        work = [] if start in index else [enter(start)]
        while work:
            node, successors = work[-1]
            for nxt in successors:
                if nxt not in index:
                    work.append(enter(nxt))
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            else:  # every successor done: pass the low link up, pop a finished component
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while not component or component[-1] != node:
                        component.append(stack.pop())
                        on_stack.discard(component[-1])
                    if len(component) > 1:
                        found.append(sorted(component))
    return sorted(found)


def registration_edges(imports: list[Import]) -> set[tuple[str, str]]:
    """Module-level imports, between CLI modules, of the app a command registers on."""
    return {
        (i.source, i.target)
        for i in imports
        if i.kind == "module"
        and i.registers
        and i.source.startswith(CLI + ".")
        and (i.target + ".").startswith(CLI + ".")
    }


def _functions(node: ast.AST, prefix: str = ""):
    """``(qualname, node)`` for every function under ``node``, qualified as Python does."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield prefix + child.name, child
            yield from _functions(child, f"{prefix}{child.name}.<locals>.")
        else:
            inner = f"{prefix}{child.name}." if isinstance(child, ast.ClassDef) else prefix
            yield from _functions(child, inner)


def wide_functions(root: Path, packages=PACKAGES, limit: int = MAX_PARAMS) -> list[Wide]:
    """Functions with more than ``limit`` parameters, in module order."""
    found = []
    for module, path in library_files(root, packages).items():
        rel = path.relative_to(root).as_posix()
        core = "_kernels" in rel or rel in CORE or rel.startswith("mvbench/cli/")
        for qualname, fn in _functions(_parse(path)):
            a = fn.args
            positional = a.posonlyargs + a.args
            n = len(positional) + len(a.kwonlyargs) + (a.vararg is not None) + (a.kwarg is not None)
            if positional and positional[0].arg in ("self", "cls"):
                n -= 1
            if n > limit:
                found.append(Wide(module, qualname, n, core))
    return found


def cli_sizes(root: Path) -> list[tuple[str, int]]:
    """``(path, lines)`` of each ``mvbench/cli/*.py``, longest first."""
    sizes = [
        (p.relative_to(root).as_posix(), len(p.read_text(encoding="utf-8").splitlines()))
        for p in (root / "mvbench" / "cli").glob("*.py")
    ]
    return sorted(sizes, key=lambda s: (-s[1], s[0]))


def _bound(tree: ast.Module, module: str, name: str | None = None) -> set[str]:
    """Local names for ``module`` (``import module [as x]``), or for ``from module import name [as x]``."""
    bound = {module} if name is None and "." not in module else set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import) and name is None:
            bound |= {a.asname for a in node.names if a.name == module and a.asname}
        elif isinstance(node, ast.ImportFrom) and node.module == module and name is not None:
            bound |= {a.asname or a.name for a in node.names if a.name == name}
    return bound


def _moves(call: ast.Call, os_names: set[str]) -> bool:
    f = call.func
    if not isinstance(f, ast.Attribute) or f.attr not in ("replace", "rename"):
        return False
    if isinstance(f.value, ast.Name) and f.value.id in os_names:
        return True
    literal = isinstance(f.value, (ast.Constant, ast.JoinedStr))
    return len(call.args) == 1 and not call.keywords and not literal


def _option_keys(value: ast.expr) -> set:
    if isinstance(value, ast.Dict):
        return {k.value for k in value.keys if isinstance(k, ast.Constant)}
    if isinstance(value, ast.Call) and ast.unparse(value.func) == "dict":
        return {k.arg for k in value.keywords}
    return set()


def _file_facts(tree: ast.Module) -> dict:
    """What one file does with each infrastructure concept (the numba entry: its option dicts' names)."""
    os_names, cv2_names = _bound(tree, "os"), _bound(tree, "cv2")
    toml_names = _bound(tree, "tomllib") | _bound(tree, "tomli")
    progress = _bound(tree, "rich.progress", "Progress") | {"rich.progress.Progress"}
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)]
    called = [ast.unparse(c.func).rpartition(".") for c in calls]  # (receiver, ".", name)
    options = [
        t.id
        for node in tree.body
        if isinstance(node, (ast.Assign, ast.AnnAssign)) and _option_keys(node.value) & {"cache", "nogil"}
        for t in getattr(node, "targets", [getattr(node, "target", None)])
        if isinstance(t, ast.Name)
    ]
    return {
        "hashlib": any(
            isinstance(n, ast.Import)
            and any(a.name == "hashlib" for a in n.names)
            or isinstance(n, ast.ImportFrom)
            and n.module == "hashlib"
            for n in ast.walk(tree)
        ),
        "file_moves": any(_moves(c, os_names) for c in calls),
        "progress_bars": any("".join(c) in progress for c in called),
        "video_capture": any(r in cv2_names and n == "VideoCapture" for r, _, n in called),
        "numba_options": options,
        "toml_load": any(r in toml_names and n in ("load", "loads") for r, _, n in called),
        "invalid_toml": any(
            isinstance(n, ast.Constant) and isinstance(n.value, str) and "invalid toml" in n.value.lower()
            for n in ast.walk(tree)
        ),
    }


def infrastructure(root: Path, packages=PACKAGES) -> dict[str, list[str]]:
    """Each infrastructure concept to the files (for numba options ``file:NAME``) that handle it, sorted."""
    found: dict[str, list[str]] = {}
    for path in library_files(root, packages).values():
        rel = path.relative_to(root).as_posix()
        if rel in STANDALONE:
            continue
        for key, value in _file_facts(_parse(path)).items():
            owner = (
                key == "file_moves"
                and rel == "mvbench/_atomic.py"
                or key == "video_capture"
                and rel == "mvbench/video.py"
                or key in ("toml_load", "invalid_toml")
                and rel == "mvbench/_toml.py"
                or key == "progress_bars"
                and rel.startswith("mvbench/cli/")
            )
            if key == "numba_options":
                found.setdefault(key, []).extend(f"{rel}:{name}" for name in value)
            else:
                found.setdefault(key, []).extend([rel] if value and not owner else [])
    return {k: sorted(v) for k, v in found.items()}


def measure(root: Path, packages=PACKAGES) -> dict:
    """Every measurement, as plain data (what ``--json`` prints)."""
    imports = find_imports(root, packages)
    runtime = cycles(import_graph(imports))
    module_level = cycles(import_graph(imports, kinds=("module",)))
    residual = cycles(import_graph(imports, drop=registration_edges(imports)))
    wide = wide_functions(root, packages)
    outside_core = [str(w) for w in wide if not w.core]
    sizes = [{"path": p, "lines": n, "over": n > CLI_MAX_LINES} for p, n in cli_sizes(root)]
    infra = infrastructure(root, packages)
    over = [s["path"] for s in sizes if s["over"]]
    targets = [
        ("cycles outside the CLI's command registration", len(residual), not residual),
        (
            f"functions with > {MAX_PARAMS} parameters outside kernels and lens core",
            len(outside_core),
            len(outside_core) <= MAX_PARAMS,
        ),
        ("library modules drawing a progress bar", len(infra["progress_bars"]), not infra["progress_bars"]),
        ("library files importing hashlib (<= 2)", len(infra["hashlib"]), len(infra["hashlib"]) <= 2),
        ("files moving files outside mvbench/_atomic.py", len(infra["file_moves"]), not infra["file_moves"]),
        (
            "files opening a video outside mvbench/video.py",
            len(infra["video_capture"]),
            not infra["video_capture"],
        ),
        (
            "files reading TOML outside mvbench/_toml.py",
            len(infra["toml_load"]) + len(infra["invalid_toml"]),
            not infra["toml_load"] and not infra["invalid_toml"],
        ),
        (f"CLI modules over {CLI_MAX_LINES} lines", len(over), not over),
    ]
    in_cli = [i for i in imports if (i.source + ".").startswith(CLI + ".")]
    return {
        "imports": {
            "internal": sum(i.kind != "typing" for i in imports),
            "deferred": sum(i.kind == "deferred" for i in imports),
            "deferred_outside_cli": sum(i.kind == "deferred" for i in imports)
            - sum(i.kind == "deferred" for i in in_cli),
            "typing": sum(i.kind == "typing" for i in imports),
        },
        "cycles": [
            {
                "modules": c,
                "deferred": c not in module_level,
                "registration": not any(set(r) <= set(c) for r in residual),
            }
            for c in runtime
        ],
        "cycles_with_typing": cycles(import_graph(imports, kinds=("module", "deferred", "typing"))),
        "cycles_outside_registration": residual,
        "wide_functions": [str(w) for w in wide],
        "wide_functions_outside_core": outside_core,
        "cli_sizes": sizes,
        "infrastructure": infra,
        "standalone": STANDALONE,
        "targets": [{"target": t, "value": v, "met": ok} for t, v, ok in targets],
    }


def _text(r: dict) -> str:
    imp, wide = r["imports"], r["wide_functions_outside_core"]
    out = [
        "== import cycles ==",
        f"internal imports: {imp['internal']} ({imp['deferred']} inside functions, "
        f"{imp['deferred_outside_cli']} of those outside {CLI}); TYPE_CHECKING imports: {imp['typing']}",
        f"cycles without TYPE_CHECKING imports: {len(r['cycles'])}",
    ]
    for c in r["cycles"]:
        notes = (
            [str(len(c["modules"]))]
            + ["through deferred imports"] * c["deferred"]
            + ["the CLI's command registration"] * c["registration"]
        )
        out.append(f"  [{', '.join(notes)}] {' '.join(c['modules'])}")
    for title, found in (
        ("cycles with TYPE_CHECKING imports", r["cycles_with_typing"]),
        ("cycles left without the command registration", r["cycles_outside_registration"]),
    ):
        out += [f"{title}: {len(found)}"] + [f"  [{len(c)}] {' '.join(c)}" for c in found]
    out += [
        "",
        f"== functions with more than {MAX_PARAMS} parameters ==",
        f"all: {len(r['wide_functions'])}; outside kernels and lens core: {len(wide)}",
    ]
    out += [f"  {w}" + ("" if w in wide else "  [core]") for w in r["wide_functions"]]
    out += ["", "== CLI module sizes (lines) =="]
    out += [f"  {s['lines']:5d}  {s['path']}" + ("  over" if s["over"] else "") for s in r["cli_sizes"]]
    out += ["", "== infrastructure =="]
    for key, files in r["infrastructure"].items():
        out += [f"{key}: {len(files)}"] + [f"  {f}" for f in files]
    out += ["not counted (standalone):"] + [f"  {f}: {why}" for f, why in r["standalone"].items()]
    out += ["", "== targets =="]
    out += [f"{t['target']}: {t['value']} ({'met' if t['met'] else 'not met'})" for t in r["targets"]]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--root",
        type=Path,
        default=Path(__file__).resolve().parent.parent,
        help="repository root (default: this script's parent's parent)",
    )
    parser.add_argument("--packages", default=",".join(PACKAGES), help="comma-separated packages to measure")
    parser.add_argument("--json", action="store_true", help="print the measurements as JSON")
    parser.add_argument("--check", action="store_true", help="exit 1 when a target is not met")
    args = parser.parse_args(argv)
    report = measure(args.root, tuple(args.packages.split(",")))
    print(json.dumps(report, indent=2) if args.json else _text(report))
    return int(args.check and not all(t["met"] for t in report["targets"]))


if __name__ == "__main__":
    sys.exit(main())
