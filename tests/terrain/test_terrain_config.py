import pytest
from pydantic import ValidationError

from prior_common.terrain import TerrainConfig


def test_defaults_match_the_paper():
    cfg = TerrainConfig()
    assert (cfg.rows, cfg.cols, cfg.tile_size) == (10, 20, 8.0)
    assert cfg.proportions == {"pyramid_stairs": 0.2, "inverted_stairs": 0.2, "boxes": 0.2, "plane": 0.1, "gaps": 0.0}
    assert cfg.step_height == (0.05, 0.23) and cfg.box_height == (0.05, 0.20)
    assert cfg.used_kinds == ["pyramid_stairs", "inverted_stairs", "boxes", "plane"]
    assert cfg.stair_steps == 8


def test_every_field_is_documented():
    for name, info in TerrainConfig.model_fields.items():
        assert info.description, name


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"proportions": {"stairs": 1.0}}, "stairs"),
        ({"proportions": {"plane": -1.0}}, "proportions"),
        ({"proportions": {"plane": 0.0}}, "proportions"),
        ({"step_height": (0.3, 0.1)}, "step_height"),
        ({"gap_width": (-0.1, 0.5)}, "gap_width"),
        ({"max_boxes": 20}, "max_boxes"),
        ({"box_count": 60}, "max_boxes"),
        ({"max_init_level": 10}, "max_init_level"),
        ({"cols": 3}, "cols"),
        ({"stairs_platform": 7.9}, "stairs_platform"),
        ({"gap_width": (0.1, 3.0), "proportions": {"gaps": 1.0}}, "gap_platform"),
        ({"unknown_field": 1}, "unknown_field"),
    ],
)
def test_invalid_values_name_the_field(overrides, field):
    with pytest.raises(ValidationError, match=field):
        TerrainConfig(**overrides)


def test_zero_weight_types_are_not_checked():
    # gaps would not fit this tile, but gaps gets no column.
    TerrainConfig(gap_width=(0.1, 3.0), proportions={"plane": 1.0, "gaps": 0.0})


def test_loads_from_plain_data():
    cfg = TerrainConfig.model_validate({"step_height": [0.04, 0.2], "rows": 5, "max_init_level": 3})
    assert cfg.step_height == (0.04, 0.2)
