"""Feature sources: the frozen backbone + decoder's pose token per crop (:mod:`distill.features.base`)."""

from distill.features.base import FeatureSource as FeatureSource
from distill.features.cached import CachedFeatures as CachedFeatures
from distill.features.cached import write_tokens as write_tokens
from distill.features.callable import CallableFeatures as CallableFeatures
from distill.features.synthetic import SyntheticEncoder as SyntheticEncoder
from distill.features.synthetic import SyntheticFeatures as SyntheticFeatures
