"""Command-line argument types accept what they say and reject the rest with a clear message."""

import argparse

import pytest

from applenbv import _argtypes as argtypes


@pytest.mark.parametrize(
    ("parse", "text", "expected"),
    [
        (argtypes.positive_int, "3", 3),
        (argtypes.non_negative_int, "0", 0),
        (argtypes.positive_float, "0.005", 0.005),
        (argtypes.image_size, "160x120", (160, 120)),
        (argtypes.image_size, "640X480", (640, 480)),
    ],
)
def test_valid_values_parse(parse: object, text: str, expected: object) -> None:
    assert parse(text) == expected  # type: ignore[operator]


@pytest.mark.parametrize(
    ("parse", "text"),
    [
        (argtypes.positive_int, "0"),
        (argtypes.positive_int, "two"),
        (argtypes.non_negative_int, "-1"),
        (argtypes.positive_float, "0"),
        (argtypes.positive_float, "nan"),
        (argtypes.positive_float, "inf"),
        (argtypes.image_size, "160"),
        (argtypes.image_size, "4x4"),
        (argtypes.image_size, "160x-1"),
    ],
)
def test_invalid_values_name_what_was_expected(parse: object, text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=f"expected .*got '{text}'"):
        parse(text)  # type: ignore[operator]
