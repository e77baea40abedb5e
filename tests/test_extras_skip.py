"""The README's test command passes after the README's install (no optional extras): every test
that needs an extra skips and says which one. Checked here by running the test modules that touch
the extras with their modules hidden (``tests/no_extras.py``), and by reading every test module for
an import of an extra that nothing guards."""

import ast
import re
import subprocess
import sys
import time
from pathlib import Path

from optional import EXTRAS

HERE = Path(__file__).resolve().parent
# what marks a module as touching an extra or the Pose2Sim demo data (directly or through the CLI)
TOUCHES = re.compile(
    r'needs\(|importorskip\(|to_hdf\(|"c3d"|find_spec\("Pose2Sim"\)|distribution\("pose2sim"\)|'
    r"^\s*(import|from) (ezc3d|tables|torch)\b",
    re.M,
)


def _touching_modules() -> list[Path]:
    return sorted(
        p for p in HERE.glob("test_*.py") if p.name != Path(__file__).name and TOUCHES.search(p.read_text())
    )


def test_tests_that_need_an_extra_skip_without_it():
    modules = _touching_modules()
    assert {"test_interop.py", "test_import_people.py", "test_models_torch.py"} <= {p.name for p in modules}
    t0 = time.perf_counter()
    run = subprocess.run(
        [
            sys.executable,
            str(HERE / "no_extras.py"),
            "-q",
            "-p",
            "no:cacheprovider",
            "-p",
            "no:xdist",
            "-rs",
            *map(str, modules),
        ],
        cwd=HERE.parent,
        capture_output=True,
        text=True,
        timeout=900,
    )
    tail = run.stdout[-3000:]
    assert run.returncode == 0, tail + run.stderr[-2000:]
    summary = run.stdout.strip().splitlines()[-1]
    assert "failed" not in summary and "error" not in summary and " skipped" in summary, summary
    skips = [line for line in run.stdout.splitlines() if line.startswith("SKIPPED")]
    for module, extra in EXTRAS.items():  # each extra's tests skip, naming the extra to install
        assert any(f"needs {module}: pip install 'mvbench[{extra}]'" in s for s in skips), (module, skips)
    assert all("pip install" in s for s in skips), skips  # every skip says what to install
    assert time.perf_counter() - t0 < 300  # a CI check that stays cheap


def _guarded(node: ast.AST, parents: dict) -> bool:
    """Inside a ``try`` whose handlers catch ImportError (or ModuleNotFoundError)."""
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.Try):
            names = {getattr(h.type, "id", None) for h in node.handlers}
            names |= {
                getattr(e, "id", None)
                for h in node.handlers
                if isinstance(h.type, ast.Tuple)
                for e in h.type.elts
            }
            if names & {"ImportError", "ModuleNotFoundError", "Exception"}:
                return True
    return False


def test_every_import_of_an_extra_in_the_tests_is_guarded():
    """An extra is reached through ``@needs``, ``pytest.importorskip`` or a guarded import, never a
    bare ``import torch`` that fails collection without the extra."""
    bare = []
    for path in sorted(HERE.glob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            else:
                continue
            if any(n.split(".")[0] in EXTRAS for n in names) and not _guarded(node, parents):
                bare.append(f"{path.name}:{node.lineno}")
    assert not bare, f"unguarded imports of an optional extra: {bare}"
