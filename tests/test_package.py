"""The installed package exposes its version and error type."""

import applenbv


def test_version_matches_the_crate() -> None:
    assert applenbv.__version__ == "0.1.0"


def test_nbv_error_is_a_value_error() -> None:
    assert issubclass(applenbv.NbvError, ValueError)
