"""Config building: preset merging (explicit flags win), range validation, derived defaults."""

from __future__ import annotations

import pytest

from stereo2view.config import (
    DEFAULT_RANGE,
    DEFAULT_VIEWS,
    SETTINGS,
    DisparityConfig,
    InputConfig,
    build_config,
    evenly_spaced,
    list_presets,
    load_preset,
    merge_settings,
    parse_preset,
)
from stereo2view.errors import S2VError
from stereo2view.synthesis.views import SynthesisConfig
from stereo2view.types import DisparityRange

IN = ["movie.mkv"]


def test_every_builtin_preset_loads_and_names_known_settings():
    presets = {p.name: p for p in list_presets()}
    assert {"3d-movie", "kitti", "middlebury", "comfort", "lookingglass"} <= set(presets)
    for p in presets.values():
        assert p.description
        assert set(p.settings) <= set(SETTINGS)
        build_config(IN, preset=p)  # every preset makes a valid config on its own


def test_builtin_preset_values():
    assert load_preset("3d-movie").settings["range"] == (-100.0, 100.0)
    assert load_preset("kitti").settings["range"] == (0.0, 192.0)
    assert load_preset("middlebury").settings["range"] == (0.0, 320.0)
    comfort = build_config(IN, preset="comfort")
    assert comfort.views.positions == (0.25, 0.75)
    assert comfort.output.pack == "auto"
    lg = build_config(IN, preset="lookingglass")
    assert len(lg.views.positions) in (45, 48)
    assert lg.output.pack == "quilt"
    assert lg.views.positions[0] == 0.0 and lg.views.positions[-1] == 1.0


def test_defaults_without_flags():
    cfg = build_config(IN)
    assert cfg.disparity.model == "sgbm"
    assert cfg.disparity.range is None  # DEFAULT_RANGE, narrowed for small images
    assert cfg.views.positions == evenly_spaced(DEFAULT_VIEWS)
    assert cfg.output.pack == "auto" and cfg.output.export == () and cfg.output.path is None
    assert cfg.input == InputConfig(paths=("movie.mkv",))
    assert cfg.synthesis == SynthesisConfig()


def test_explicit_flag_overrides_preset_and_unset_flags_keep_it():
    cfg = build_config(IN, {"range": (-50, 20)}, preset="kitti")
    assert cfg.disparity.range == DisparityRange(-50, 20)
    cfg = build_config(IN, {"pack": "sbs"}, preset="comfort")
    assert cfg.views.positions == (0.25, 0.75) and cfg.output.pack == "sbs"
    cfg = build_config(IN, {"export": ("disparity",)}, preset="comfort")
    assert cfg.views.positions == (0.25, 0.75)  # the preset asks for views: they stay


def test_views_and_positions_are_one_setting():
    cfg = build_config(IN, {"views": 3}, preset="comfort")
    assert cfg.views.positions == (0.0, 0.5, 1.0)
    cfg = build_config(IN, {"positions": (0.1, 0.9), "pack": "tab"}, preset="lookingglass")
    assert cfg.views.positions == (0.1, 0.9) and cfg.output.pack == "tab"
    assert merge_settings({"views": 5, "range": (0, 1)}, {"positions": (0.5,)}) == {
        "range": (0, 1),
        "positions": (0.5,),
    }


def test_export_without_view_flags_writes_only_exrs():
    cfg = build_config(IN, {"export": "disparity,confidence"})
    assert cfg.output.export == ("disparity", "confidence")
    assert cfg.output.pack == "none" and cfg.views.positions == ()
    cfg = build_config(IN, {"export": ("disparity",), "views": 3})
    assert len(cfg.views.positions) == 3 and cfg.output.pack == "auto"
    cfg = build_config(IN, {"export": ("disparity",)}, preset="3d-movie")  # range-only preset
    assert cfg.output.pack == "none"


@pytest.mark.parametrize("lo,hi", [(5, 5), (10, -10), (float("nan"), 3), (0, float("inf"))])
def test_bad_range_is_rejected(lo, hi):
    with pytest.raises(S2VError, match="range"):
        build_config(IN, {"range": (lo, hi)})


def test_range_must_fit_the_image():
    d = DisparityConfig(range=DisparityRange(-100, 100))
    assert d.range_for(400) == DisparityRange(-100, 100)
    with pytest.raises(S2VError, match="wider than the image"):
        d.range_for(96)


def test_default_range_narrows_for_small_images():
    d = DisparityConfig()
    assert d.range_for(1920) == DisparityRange(*DEFAULT_RANGE)
    assert d.range_for(96) == DisparityRange(-24, 24)


def test_signed_and_positive_ranges_accepted():
    for r in [(-100, 100), (0, 192), (-30, -5), (3.5, 40.25)]:
        assert build_config(IN, {"range": r}).disparity.range == DisparityRange(*r)


@pytest.mark.parametrize(
    "settings,match",
    [
        ({"pack": "sbs"}, "exactly two"),
        ({"pack": "hsbs", "positions": (0.5,)}, "exactly two"),
        ({"pack": "bogus"}, "unknown --pack"),
        ({"layout": "xyz"}, "unknown --layout"),
        ({"export": "disparity,normals"}, "unknown --export"),
        ({"export": "depth"}, "focal-px"),
        ({"export": "depth", "focal_px": 1000}, "baseline"),
        ({"pack": "none"}, "nothing to write"),
        ({"step": 0}, "--step"),
        ({"frames": 0}, "--frames"),
        ({"start": -1}, "--start"),
        ({"views": 0}, "--views"),
        ({"focal_px": -3}, "focal"),
        ({"positions": ()}, "positions"),
        ({"positions": (0.5, float("nan"))}, "finite"),
        ({"views": "many"}, "bad value"),
        ({"nonsense": 1}, "unknown setting"),
    ],
)
def test_invalid_settings(settings, match):
    with pytest.raises(S2VError, match=match):
        build_config(IN, settings)


def test_depth_export_with_camera():
    cfg = build_config(
        IN, {"export": "disparity,depth", "focal_px": 1000.0, "baseline": 0.065, "disparity_at_infinity": -20}
    )
    assert cfg.camera.complete and cfg.camera.disparity_at_infinity == -20


def test_input_count():
    with pytest.raises(S2VError, match="two"):
        build_config(["a", "b", "c"])
    assert len(build_config(["l.mp4", "r.mp4"]).input.paths) == 2


def test_preset_file_tables_and_errors(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text(
        'description = "x"\n[disparity]\nrange = [-8, 24]\n[views]\nviews = 3\n'
        '[output]\npack = "quilt"\nquilt_grid = "3x1"\n[synthesis]\nhole_blend = 0\n'
    )
    cfg = build_config(IN, {"views": 2, "pack": "sbs"}, preset=str(f))
    assert cfg.disparity.range == DisparityRange(-8, 24)
    assert cfg.views.positions == (0.0, 1.0) and cfg.output.pack == "sbs"
    assert cfg.synthesis.hole_blend == 0
    assert load_preset(f).as_flags().startswith("--range -8 24 --views 3 --pack quilt --quilt-grid 3x1")

    with pytest.raises(S2VError, match="not valid TOML"):
        parse_preset("range = [", "bad", "bad.toml")
    with pytest.raises(S2VError, match="unknown setting 'colour'"):
        parse_preset("colour = 1", "bad", "bad.toml")
    with pytest.raises(S2VError, match=r"belongs in \[disparity\]"):
        parse_preset("[output]\nrange = [0, 1]", "bad", "bad.toml")
    with pytest.raises(S2VError, match="bad value"):
        parse_preset("[disparity]\nrange = [1, 2, 3]", "bad", "bad.toml")
    with pytest.raises(S2VError, match="unknown synthesis setting"):
        parse_preset("[synthesis]\nbogus = 1", "bad", "bad.toml")
    with pytest.raises(S2VError, match="unknown preset 'nope'"):
        load_preset("nope")
    with pytest.raises(S2VError, match="cannot read preset file"):
        load_preset(tmp_path / "missing.toml")


def test_backend_options_and_temporal_tables():
    p = parse_preset(
        '[disparity]\nmodel = "sgbm"\n[disparity.options]\nblock_size = 7\n'
        '[temporal]\nmode = "on"\nmemory = 6.0\nflow = true\n',
        "t",
        "t.toml",
    )
    cfg = build_config(IN, {"options": ["lr_tol=2", "block_size=9"], "temporal_cut": 0.2}, preset=p)
    assert dict(cfg.disparity.options) == {"block_size": 9, "lr_tol": 2}  # merged key by key
    assert cfg.temporal.mode == "on" and cfg.temporal.memory == 6.0 and cfg.temporal.flow
    assert cfg.temporal.cut == 0.2
    assert "--model-option block_size=7" in p.as_flags() and "--temporal-memory 6" in p.as_flags()
    with pytest.raises(S2VError, match=r"belongs in \[temporal\]"):
        parse_preset("[disparity]\nmemory = 3", "bad", "bad.toml")
    with pytest.raises(S2VError, match="--temporal-change"):
        build_config(IN, {"temporal_change": 0})
    with pytest.raises(S2VError, match="KEY=VALUE"):
        build_config(IN, {"options": ["block_size"]})


def test_every_setting_has_a_flag_a_table_and_a_checked_default():
    tables = {s.table for s in SETTINGS.values()}
    assert tables == {"input", "disparity", "temporal", "views", "output", "camera", "runtime"}
    for key, s in SETTINGS.items():
        assert s.flag.startswith("--") and s.help_text()
        if s.default not in (None, ()) and s.kind not in ("options", "range"):
            assert s.parse(s.default) == s.default, key
