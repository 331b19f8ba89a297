"""A scene that reads at a glance: widths on screen, a visible hit plane, honest ellipsoid scale, short labels and plain tooltips."""
from __future__ import annotations

import numpy as np

from cyboracket_console.params import DEFAULT_REGISTRY
from cyboracket_console.viser_app.panels import MAX_SLIDER_LABEL_CHARS, ellipsoid_legend, slider_hint, slider_label
from cyboracket_console.viser_app.scene import SceneStyle


def test_slider_labels_fit_one_line_and_tooltips_name_the_parameter_with_its_unit():
    for spec in DEFAULT_REGISTRY.specs:
        label, hint = slider_label(spec), slider_hint(spec)
        assert len(label) <= MAX_SLIDER_LABEL_CHARS + 1, label
        if spec.unit:
            assert label.endswith(f"[{spec.unit}]") and f" {spec.unit}" in hint, (label, hint)
        assert hint.startswith(spec.label) and spec.name in hint
        assert spec.path not in hint  # the internal config path is not what the operator knows


def test_ellipsoid_legend_states_the_display_scale_and_the_true_sigmas():
    text = ellipsoid_legend(3.0, np.array([0.02, 0.05, 0.04]))
    assert "x3" in text and "5.0 / 4.0 / 2.0 cm" in text
    assert "x1" in ellipsoid_legend(1.0, None)


def test_the_default_style_reads_on_the_court():
    s = SceneStyle()
    assert s.trajectory_px >= 4.0 and s.footprint_px >= 3.0  # screen-space widths: readable at any distance
    assert s.hit_plane_opacity >= 0.2  # with an opaque outline at z0
    # the hit plane's colour differs from the court's light blue in hue (not only in opacity)
    court_blue = np.array([90, 160, 255])
    assert np.abs(np.array(s.hit_plane) - court_blue).max() >= 60
    # 4-7 cm sigmas are a few pixels at 10 m: drawn magnified, and the legend says by how much
    assert s.ellipsoid_scale >= 2.0
