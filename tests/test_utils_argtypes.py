"""argparse value types shared by the entry points."""

from __future__ import annotations

import argparse

import pytest

from segtrack.utils.argtypes import image_size, positive_int


def test_positive_int() -> None:
    assert positive_int("3") == 3
    for bad in ("0", "-2", "x", ""):
        with pytest.raises(argparse.ArgumentTypeError, match="positive integer"):
            positive_int(bad)


def test_image_size_quotes_the_whole_value() -> None:
    assert image_size("192x320") == (192, 320)
    assert image_size("64X96") == (64, 96)
    # Regression: '192x' said "expected a positive integer, got ''".
    for bad in ("192x", "x320", "0x5", "axb"):
        with pytest.raises(argparse.ArgumentTypeError, match=rf"HEIGHTxWIDTH.*got '{bad}'"):
            image_size(bad)
    with pytest.raises(argparse.ArgumentTypeError, match="HEIGHTxWIDTH"):
        image_size("192")
