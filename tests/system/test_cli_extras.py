"""A command whose optional extra is missing says which extra to install, and exits."""

from __future__ import annotations

import pytest

from services.cli import extras


def test_a_missing_extra_names_itself_and_the_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(extras.EXTRAS, "tune", ("optuna", "no_such_module_for_stereonav"))
    with pytest.raises(SystemExit, match=r"stereonav tune needs the 'tune' extra "
                                         r"\(no_such_module_for_stereonav not installed\): "
                                         r"pip install 'stereonav\[tune\]'"):
        extras.require("tune", "stereonav tune")


def test_an_installed_extra_passes() -> None:
    extras.require("tune", "stereonav tune")  # make setup installs it: nothing raised
