"""The optional extras a test may need, and the skip that says which one to install.

The README's install (``pip install -e '.[test]'``) has none of them; every test that needs one
carries ``@needs("module")`` and skips with the line below instead of failing
(``tests/test_extras_skip.py`` runs them with the extras hidden and checks that).
"""

import importlib.util

import pytest

#: module → the extra that installs it
EXTRAS = {"ezc3d": "interop", "tables": "interop", "torch": "torch"}


def needs(module: str):
    """A skip mark for a test that needs ``module``, naming the extra that installs it."""
    return pytest.mark.skipif(
        importlib.util.find_spec(module) is None,
        reason=f"needs {module}: pip install 'mvbench[{EXTRAS[module]}]'",
    )
