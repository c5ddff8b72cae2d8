"""Mode kinds (core.mode_kind): one code per lateral x vertical sub-model, decoded in one place.

Oracle: the sub-model names themselves (``LATERAL``, ``VERTICAL``).
"""
from __future__ import annotations

import itertools

import numpy as np

from shepf_ros.core.mode_kind import LATERAL, VERTICAL, ModeKind, level, turning


def test_every_pair_of_sub_models_has_one_kind_that_decodes_to_it():
    pairs = list(itertools.product(LATERAL, VERTICAL))
    kinds = [ModeKind.of(lat, ver) for lat, ver in pairs]
    assert sorted(kinds) == list(ModeKind)  # one kind per pair, no other
    for (lat, ver), kind in zip(pairs, kinds, strict=True):
        assert (kind.lateral, kind.vertical) == (lat, ver)
        assert bool(turning(kind)) == (lat == "turning") and bool(level(kind)) == (ver == "constant_height")
    codes = np.array(kinds, np.int64)  # the decoders work on the int arrays the kernels get
    np.testing.assert_array_equal(turning(codes), [lat == "turning" for lat, _ in pairs])
    np.testing.assert_array_equal(level(codes), [ver == "constant_height" for _, ver in pairs])
