"""Parameter registry and config-tree paths: typed refusals, ranges, application to the right stage, save/load."""
import math

import pytest

from cyboracket_console.params import DEFAULT_REGISTRY, ParamError, ParamRegistry, from_dict, to_dict, validate
from pipeline.config import ConfigPathError, PipelineConfig, get_path, replace_path

REQUIRED = ("gate_confidence", "bounce_height", "restitution", "k1", "k2", "hit_height", "reaction_window_min",
            "reaction_window_max", "export_max_sigma", "swing_lead", "tracker_extrapolation_frames",
            "tracker_reset_gap", "detector_confidence", "acquisition_confidence", "hue_min", "hue_max", "saturation_min", "value_min")


def test_registry_covers_the_thresholds_and_defaults_match_the_config():
    config = PipelineConfig()
    for name in REQUIRED:
        spec = DEFAULT_REGISTRY.spec(name)
        assert spec.min <= spec.default <= spec.max
        assert get_path(config, spec.path) == pytest.approx(spec.default)


@pytest.mark.parametrize("name,value,fragment", [
    ("no_such_param", 1.0, "unknown parameter"), ("restitution", math.nan, "finite"), ("restitution", math.inf, "finite"),
    ("restitution", 1.2, "outside"), ("hit_height", "high", "expected a number"), ("k2", True, "boolean"),
    ("tracker_extrapolation_frames", 2.5, "whole number"),
])  # fmt: skip
def test_validate_refuses_with_a_clear_message(name, value, fragment):
    with pytest.raises(ParamError, match=fragment):
        validate(name, value)


def test_unknown_name_lists_valid_names():
    with pytest.raises(ParamError) as err:
        validate("gate", 0.9)
    assert "gate_confidence" in str(err.value)


def test_apply_changes_only_the_named_stage_value():
    base = PipelineConfig()
    new = DEFAULT_REGISTRY.apply(base, {"restitution": 0.8, "reaction_window_max": 1.2, "tracker_extrapolation_frames": 7})
    assert new.estimation.model.restitution == 0.8
    assert new.planner.reaction_window_s == (base.planner.reaction_window_s[0], 1.2)
    assert new.perception.tracker.max_missed_frames == 7 and isinstance(new.perception.tracker.max_missed_frames, int)
    assert base.estimation.model.restitution == 0.75  # the old tree is untouched
    assert new.estimation.model.k2_per_m == base.estimation.model.k2_per_m


def test_apply_reports_a_stage_invariant_as_param_error():
    with pytest.raises(ParamError, match="reaction_window_max"):
        DEFAULT_REGISTRY.apply(PipelineConfig(), {"reaction_window_min": 0.5, "reaction_window_max": 0.4})


def test_bad_paths_raise_config_path_error():
    with pytest.raises(ConfigPathError, match="no field"):
        replace_path(PipelineConfig(), "estimation.nope", 1.0)
    with pytest.raises(ConfigPathError, match="tuple"):
        replace_path(PipelineConfig(), "planner.reaction_window_s[5]", 1.0)


def test_param_set_round_trip_through_json(tmp_path):
    tuned = DEFAULT_REGISTRY.apply(PipelineConfig(), {"k2": 0.02, "hue_min": 50.0})
    path = tmp_path / "set.json"
    DEFAULT_REGISTRY.save(tuned, path)
    loaded = DEFAULT_REGISTRY.load(path)
    assert DEFAULT_REGISTRY.values(loaded) == DEFAULT_REGISTRY.values(tuned)
    assert from_dict(to_dict(tuned)).estimation.model.k2_per_m == 0.02
    with pytest.raises(ParamError, match="format"):
        from_dict({"format": "other/9", "values": {}})


def test_duplicate_names_rejected():
    spec = DEFAULT_REGISTRY.spec("k1")
    with pytest.raises(ValueError):
        ParamRegistry((spec, spec))


def test_every_range_pair_is_refused_inverted_like_the_reaction_window():
    # The task filter's hue band has no invariant of its own: inverted, it silently empties the colour mask.
    for values in ({"hue_min": 300.0, "hue_max": 10.0}, {"hue_min": 80.0, "hue_max": 80.0}, {"hue_min": 120.0},
                   {"reaction_window_min": 0.5, "reaction_window_max": 0.4}):  # fmt: skip
        with pytest.raises(ParamError, match="below"):
            DEFAULT_REGISTRY.apply(PipelineConfig(), values)
    with pytest.raises(ParamError, match="hue_min"):
        DEFAULT_REGISTRY.validate_many({"hue_min": 300.0, "hue_max": 10.0})
    ok = DEFAULT_REGISTRY.apply(PipelineConfig(), {"hue_min": 20.0, "hue_max": 140.0})
    assert ok.perception.task_filter.hue_range_deg == (20.0, 140.0)
    names = {(p.low, p.high) for p in DEFAULT_REGISTRY.pairs}
    assert names == {("reaction_window_min", "reaction_window_max"), ("hue_min", "hue_max")}


def test_json_boundaries_take_numbers_only_while_the_command_line_may_give_text():
    assert DEFAULT_REGISTRY.validate("hit_height", "1.0") == 1.0  # --param hit_height=1.0
    for bad in ("1.0", None, [1.0], {"v": 1}):
        with pytest.raises(ParamError, match="expected a number"):
            DEFAULT_REGISTRY.validate("hit_height", bad, allow_text=False)
    with pytest.raises(ParamError, match="string"):
        from_dict({"format": "cyboracket.params/1", "values": {"hit_height": "1.0"}})  # a saved set is JSON
    with pytest.raises(ParamError, match="expected a number"):
        DEFAULT_REGISTRY.validate("hit_height", 10**400)  # beyond float range: a refusal, not OverflowError


def test_refusals_quote_a_short_prefix_of_the_input():
    with pytest.raises(ParamError) as err:
        DEFAULT_REGISTRY.validate("hit_height", "x" * 100_000)
    assert len(str(err.value)) < 200 and "100002 chars" in str(err.value)
    with pytest.raises(ParamError) as err:
        DEFAULT_REGISTRY.validate("n" * 100_000, 1.0)
    assert len(str(err.value)) < 1000
