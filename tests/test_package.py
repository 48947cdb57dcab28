"""The installed package exposes its version and error type."""

import applenbv


def test_version_matches_the_crate() -> None:
    assert applenbv.__version__ == "0.1.0"


def test_nbv_error_is_a_value_error() -> None:
    assert issubclass(applenbv.NbvError, ValueError)


def test_every_public_name_resolves() -> None:
    missing = [name for name in applenbv.__all__ if not hasattr(applenbv, name)]
    assert missing == []


def test_importing_the_core_does_not_import_the_simulator() -> None:
    """`import applenbv` stays light: PyBullet and matplotlib load only with the world/episode."""
    import subprocess
    import sys

    code = "import sys, applenbv; print('pybullet' in sys.modules, 'matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False False"


def test_unknown_attribute_is_an_attribute_error() -> None:
    import pytest

    with pytest.raises(AttributeError, match="no_such_name"):
        _ = applenbv.no_such_name  # type: ignore[attr-defined]
