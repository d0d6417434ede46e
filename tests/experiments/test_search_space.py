"""The declared search space: the defaults inside it, a drawn setting reaching the params
objects the evaluation takes, and bad settings refused."""

from __future__ import annotations

import dataclasses

import optuna
import pytest

from shared.experiments.search_space import (
    PARAMETERS,
    SEARCH_SPACE,
    MethodSetting,
    defaults,
    method_setting,
    suggest,
)


def test_every_default_lies_inside_its_range():
    values = defaults()
    assert set(values) == set(PARAMETERS)
    for p in SEARCH_SPACE:
        assert p.contains(values[p.name]), (p.name, values[p.name], p.low, p.high)


def test_every_parameter_names_a_field_and_says_why():
    names = [p.name for p in SEARCH_SPACE]
    assert len(names) == len(set(names))
    for p in SEARCH_SPACE:
        assert p.low < p.high and p.scale in ("linear", "log", "int") and len(p.why) > 20, p
        if p.scale == "log":
            assert p.low > 0, p
    # the space covers gains, thresholds, patience, coherence and the database
    prefixes = {n.rsplit(".", 1)[0] for n in names}
    assert {"navigator", "navigator.thresholds", "navigator.coherence", "navigation",
            "recognition", "database"} <= prefixes


def test_the_defaults_give_the_methods_own_params():
    assert method_setting(defaults()) == MethodSetting()


def test_a_drawn_setting_reaches_the_params_objects():
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=3))
    trial = study.ask()
    values = suggest(trial)
    setting = method_setting(values)
    for p in SEARCH_SPACE:
        obj = setting
        for part in p.name.split("."):
            obj = getattr(obj, part)
        assert obj == values[p.name] and p.contains(obj), p.name
        if p.scale == "int":
            assert isinstance(obj, int), p.name
    # the draw changed the objects (a random draw equal to every default cannot happen)
    assert setting.navigator != MethodSetting().navigator
    assert setting.navigator.thresholds != MethodSetting().navigator.thresholds
    # untouched fields keep their defaults
    assert setting.navigator.period_s == MethodSetting().navigator.period_s
    assert setting.recognition.max_pairs == MethodSetting().recognition.max_pairs


def test_a_partial_setting_changes_only_what_it_names():
    setting = method_setting({"navigator.thresholds.scale": 0.004, "database.scale_ratio": 1.15})
    base = MethodSetting()
    assert setting.navigator.thresholds == dataclasses.replace(base.navigator.thresholds,
                                                               scale=0.004)
    assert setting.database == dataclasses.replace(base.database, scale_ratio=1.15)
    assert setting.navigation == base.navigation and setting.recognition == base.recognition


@pytest.mark.parametrize("values, says", [
    ({"navigator.no_such_gain": 1.0}, "not a parameter"),
    ({"navigator.rate_x": 9.0}, "outside its range"),
    ({"navigator.reached_after": 2.5}, "outside its range"),
])
def test_a_setting_outside_the_space_is_refused(values, says):
    with pytest.raises(ValueError, match=says):
        method_setting(values)
