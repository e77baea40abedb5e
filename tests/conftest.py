"""Shared fixtures: a small synthetic cohort written once per test session."""

import os
import shutil
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# One XLA compilation cache for the whole test session (this process and the CLI subprocesses it
# starts): the many short training runs on the same tiny config compile the same programs, and
# compiling, not running, is most of their time. Fresh per session, removed at the end, so no test
# sees a cache from an earlier run.
_JAX_CACHE = None
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _JAX_CACHE = tempfile.mkdtemp(prefix="mvbench-tests-xla-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _JAX_CACHE
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import pytest  # noqa: E402


def pytest_sessionfinish(session, exitstatus):
    if _JAX_CACHE is not None:
        shutil.rmtree(_JAX_CACHE, ignore_errors=True)


# The modules that take minutes each (measured on a 2-core box, 2026-12-24, slowest first), run
# before all others: the two workers then end on short modules instead of one worker running a
# long one while the other idles. (xdist's ``loadscope`` would order modules by their number of
# tests and put the one-test demo module last: the README's command passes --no-loadscope-reorder.)
HEAVY_MODULES = (
    "test_train.py",
    "test_demo.py",
    "test_render.py",
    "test_calib.py",
    "test_sweep.py",
    "test_sam3dbody.py",
    "test_evaluate.py",
    "test_triangulation.py",
    "test_faults_runs.py",
    "test_losses.py",
    "test_model_source.py",
)


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(HEAVY_MODULES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each module's own order kept


SMALL_COHORT = dict(
    subjects=2,
    train_subjects=2,
    sessions_per_subject=1,
    recordings_per_session=2,
    frames=120,
    cameras=4,
    seed=7,
)


@pytest.fixture(scope="session")
def small_cohort(tmp_path_factory):
    """A :class:`mvbench.cohort.Cohort`: 2 held-out infants × 2 recordings × 120 frames × 4 cameras
    (sources ``sapiens`` and ``sam3d-sim``), 2 single-camera training infants, no board videos.

    Session-scoped and shared: tests must not modify its files (copy it first).
    """
    from mvbench.synth import SynthConfig, write_cohort

    path = tmp_path_factory.mktemp("small_cohort") / "cohort"
    return write_cohort(path, SynthConfig(**SMALL_COHORT))
