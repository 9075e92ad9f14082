import pytest

from prior_common.terrain import TerrainConfig, TerrainGrid

ALL_KINDS = {"pyramid_stairs": 0.2, "inverted_stairs": 0.2, "boxes": 0.2, "plane": 0.1, "gaps": 0.1}


@pytest.fixture(scope="session")
def cfg() -> TerrainConfig:
    return TerrainConfig(proportions=ALL_KINDS)


@pytest.fixture(scope="session")
def small_grid() -> TerrainGrid:
    return TerrainGrid(TerrainConfig(rows=4, cols=5, proportions=ALL_KINDS, seed=3))
