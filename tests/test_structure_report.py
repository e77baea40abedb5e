"""tools/structure_report.py: exact answers on a synthetic package tree, and a run on this repository."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "tools" / "structure_report.py"


def _load():
    spec = importlib.util.spec_from_file_location("structure_report", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


sr = _load()

TREE = {
    "pkg/__init__.py": "",
    # a -> b -> c -> a at module level, through three spellings of an import
    "pkg/a.py": "from pkg import b\n",
    "pkg/b.py": "from . import c\n",
    "pkg/c.py": "import pkg.a\n",
    # d <-> e only through an import inside a function
    "pkg/d.py": "from pkg.e import thing\n",
    "pkg/e.py": "thing = 1\n\ndef later():\n    from pkg import d\n    return d\n",
    # f <-> g only through a TYPE_CHECKING import
    "pkg/f.py": "from typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n    from pkg.g import G\n"
    "else:\n    G = None\n",
    "pkg/g.py": "from pkg.f import G as F\n\nclass G:\n    pass\n",
    "pkg/sub/__init__.py": "",
    "pkg/sub/h.py": "from ..a import x\nfrom .. import e\n",  # relative, two levels: pkg.a and pkg.e
    "pkg/wide.py": textwrap.dedent("""\
        def nine(a, b, c, d, e, f, g, h, i):
            pass

        def eight(a, b, c, d, e, f, *args, key=None):
            pass

        class Box:
            def method(self, a, b, c, d, e, f, g, h):  # 8 without self
                pass

            @classmethod
            def build(cls, a, b, c, d, e, f, g, *, h, **kw):  # 9 without cls
                def inner(a, b, c, d, e, f, g, h, i, j):
                    pass
        """),
    "pkg/_kernels/__init__.py": "",
    "pkg/_kernels/k.py": "def kernel(a, b, c, d, e, f, g, h, i, j, k):\n    pass\n",
    "pkg/digests.py": "import hashlib\nfrom hashlib import sha1\n",
    "pkg/moves.py": textwrap.dedent("""\
        import os
        from pathlib import Path

        def move(tmp, out, name):
            os.replace(tmp, out)
        """),
    "pkg/renames.py": "def move(p, q):\n    p.rename(q)\n",
    # str.replace takes two arguments; a literal receiver is a string
    "pkg/text.py": "def clean(s):\n    return s.replace('a', 'b') + 'x'.replace('y') + f'{s}'.rename(s)\n",
    "pkg/opts.py": "OPT = dict(cache=True, nogil=True)\nFAST = {'fastmath': True}\n"
    "JIT: dict = {'cache': True}\n",
    "pkg/bars.py": "def bar():\n    from rich.progress import Progress as P\n    return P()\n",
    "pkg/notbar.py": "class Progress:\n    pass\n\nProgress()\n",
    "pkg/frames.py": "import cv2 as cv\n\ncap = cv.VideoCapture(0)\n",
    "pkg/toml.py": "import tomli as tomllib\n\ndef read(t):\n    if not t:\n"
    "        raise ValueError('invalid TOML')\n    return tomllib.loads(t)\n",
    # the CLI: the package imports a command module, which registers on its `app`; the loop is dynamic
    "mvbench/__init__.py": "",
    "mvbench/cli/__init__.py": "app = object()\n\nfrom mvbench.cli import cmd\n\nfor _m in ('other',):\n"
    "    __import__(f'mvbench.cli.{_m}')\n",
    "mvbench/cli/cmd.py": "from mvbench.cli import app\n\n@app.command()\n"
    "def cmd(a, b, c, d, e, f, g, h, i):\n    from pkg import bars\n" + "# padding\n" * 160,
    "mvbench/cli/other.py": "from mvbench.cli import app\n\n@app.command()\ndef other():\n"
    "    from rich.progress import Progress\n    Progress()\n",
}
PACKAGES = ("pkg", "mvbench")


@pytest.fixture
def root(tmp_path):
    for rel, text in TREE.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    return tmp_path


def test_imports_kinds_and_resolution(root):
    found = {(i.source, i.target, i.kind) for i in sr.find_imports(root, PACKAGES)}
    assert {
        ("pkg.a", "pkg.b", "module"),
        ("pkg.b", "pkg.c", "module"),
        ("pkg.c", "pkg.a", "module"),
        ("pkg.d", "pkg.e", "module"),
        ("pkg.e", "pkg.d", "deferred"),
        ("pkg.f", "pkg.g", "typing"),
        ("pkg.g", "pkg.f", "module"),
        ("pkg.sub.h", "pkg.a", "module"),
        ("pkg.sub.h", "pkg.e", "module"),
        ("mvbench.cli", "mvbench.cli.other", "module"),  # the dynamic __import__ loop
        ("mvbench.cli.cmd", "pkg.bars", "deferred"),
    } <= found
    assert len(found) == 14  # the 11 above, cli -> cmd, cmd -> cli, other -> cli
    assert sr.registration_edges(sr.find_imports(root, PACKAGES)) == {
        ("mvbench.cli.cmd", "mvbench.cli"),
        ("mvbench.cli.other", "mvbench.cli"),
    }


def test_cycles(root):
    imports = sr.find_imports(root, PACKAGES)
    cli = ["mvbench.cli", "mvbench.cli.cmd", "mvbench.cli.other"]
    assert sr.cycles(sr.import_graph(imports)) == [cli, ["pkg.a", "pkg.b", "pkg.c"], ["pkg.d", "pkg.e"]]
    assert sr.cycles(sr.import_graph(imports, kinds=("module", "deferred", "typing"))) == [
        cli,
        ["pkg.a", "pkg.b", "pkg.c"],
        ["pkg.d", "pkg.e"],
        ["pkg.f", "pkg.g"],
    ]
    assert sr.cycles(sr.import_graph(imports, kinds=("module",))) == [cli, ["pkg.a", "pkg.b", "pkg.c"]]
    report = sr.measure(root, PACKAGES)
    assert [(c["modules"][0], c["deferred"], c["registration"]) for c in report["cycles"]] == [
        ("mvbench.cli", False, True),
        ("pkg.a", False, False),
        ("pkg.d", True, False),
    ]
    assert report["cycles_outside_registration"] == [["pkg.a", "pkg.b", "pkg.c"], ["pkg.d", "pkg.e"]]
    assert report["imports"] == {"internal": 13, "deferred": 2, "deferred_outside_cli": 1, "typing": 1}


def test_cycles_of_a_long_chain_and_self_loops():
    chain = {f"m{i}": {f"m{i + 1}"} for i in range(5000)} | {"m5000": {"m0"}, "x": {"x"}, "y": set()}
    assert sr.cycles(chain) == [sorted(f"m{i}" for i in range(5001))]  # iterative: no recursion limit


def test_wide_functions(root):
    wide = sr.wide_functions(root, PACKAGES)
    assert [str(w) for w in wide] == [
        "pkg._kernels.k:kernel (11)",
        "pkg.wide:nine (9)",
        "pkg.wide:Box.build (9)",
        "pkg.wide:Box.build.<locals>.inner (10)",
        "mvbench.cli.cmd:cmd (9)",
    ]
    assert [w.qualname for w in wide if not w.core] == ["nine", "Box.build", "Box.build.<locals>.inner"]


def test_cli_sizes_and_infrastructure(root):
    assert sr.cli_sizes(root) == [
        ("mvbench/cli/cmd.py", 165),
        ("mvbench/cli/__init__.py", 6),
        ("mvbench/cli/other.py", 6),
    ]
    assert sr.infrastructure(root, PACKAGES) == {
        "hashlib": ["pkg/digests.py"],
        "file_moves": ["pkg/moves.py", "pkg/renames.py"],
        "progress_bars": ["pkg/bars.py"],  # not the CLI's, not a class of the same name
        "video_capture": ["pkg/frames.py"],
        "numba_options": ["pkg/opts.py:JIT", "pkg/opts.py:OPT"],
        "toml_load": ["pkg/toml.py"],
        "invalid_toml": ["pkg/toml.py"],
    }


def test_targets_and_check(root, capsys):
    report = sr.measure(root, PACKAGES)
    assert {t["target"]: (t["value"], t["met"]) for t in report["targets"]} == {
        "cycles outside the CLI's command registration": (2, False),
        "functions with > 8 parameters outside kernels and lens core": (3, True),
        "library modules drawing a progress bar": (1, False),
        "library files importing hashlib (<= 2)": (1, True),
        "files moving files outside mvbench/_atomic.py": (2, False),
        "files opening a video outside mvbench/video.py": (1, False),
        "files reading TOML outside mvbench/_toml.py": (2, False),
        "CLI modules over 160 lines": (1, False),
    }
    assert sr.main(["--root", str(root), "--packages", "pkg,mvbench"]) == 0
    out = capsys.readouterr().out
    assert "cycles outside the CLI's command registration: 2 (not met)" in out
    assert "[2, through deferred imports] pkg.d pkg.e" in out
    assert sr.main(["--root", str(root), "--packages", "pkg,mvbench", "--check"]) == 1
    capsys.readouterr()
    assert sr.main(["--root", str(root), "--packages", "pkg", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["cycles_outside_registration"] == [
        ["pkg.a", "pkg.b", "pkg.c"],
        ["pkg.d", "pkg.e"],
    ]


def test_repository_json():
    run = subprocess.run([sys.executable, str(SCRIPT), "--json"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)
    assert set(report) == {
        "imports",
        "cycles",
        "cycles_with_typing",
        "cycles_outside_registration",
        "wide_functions",
        "wide_functions_outside_core",
        "cli_sizes",
        "infrastructure",
        "standalone",
        "targets",
    }
    imports = report["imports"]
    assert imports["internal"] > 200
    assert 0 < imports["deferred_outside_cli"] < imports["deferred"] < imports["internal"]
    paths = {s["path"] for s in report["cli_sizes"]}
    assert {"mvbench/cli/__init__.py", "mvbench/cli/validate.py"} <= paths
    assert all(s["lines"] > 0 and s["over"] == (s["lines"] > 160) for s in report["cli_sizes"])
    cli = [c for c in report["cycles"] if "mvbench.cli" in c["modules"]]
    assert len(cli) == 1 and cli[0]["registration"] and "mvbench.cli.validate" in cli[0]["modules"]
    assert "mvbench/_digest.py" in report["infrastructure"]["hashlib"]
    assert "mvbench/_atomic.py" not in report["infrastructure"]["file_moves"]
    assert "mvbench/video.py" not in report["infrastructure"]["video_capture"]
    assert "distill/convert_mhr.py" in report["standalone"]
    assert len(report["wide_functions_outside_core"]) <= len(report["wide_functions"])
    assert len(report["targets"]) == 8 and all(isinstance(t["met"], bool) for t in report["targets"])
