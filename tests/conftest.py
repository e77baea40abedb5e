"""Shared fixtures: a small synthetic cohort written once per test session."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import pytest  # noqa: E402

SMALL_COHORT = dict(subjects=2, train_subjects=2, sessions_per_subject=1, recordings_per_session=2,
                    frames=120, cameras=4, seed=7)


@pytest.fixture(scope="session")
def small_cohort(tmp_path_factory):
    """A :class:`mvbench.cohort.Cohort`: 2 held-out infants × 2 recordings × 120 frames × 4 cameras
    (sources ``sapiens`` and ``sam3d-sim``), 2 single-camera training infants, no board videos.

    Session-scoped and shared: tests must not modify its files (copy it first).
    """
    from mvbench.synth import SynthConfig, write_cohort

    path = tmp_path_factory.mktemp("small_cohort") / "cohort"
    return write_cohort(path, SynthConfig(**SMALL_COHORT))
