"""Terrain from box geoms: tile generators, the tile grid, the distance curriculum (pure numpy)."""

from prior_common.terrain.config import TERRAIN_KINDS, TerrainConfig
from prior_common.terrain.curriculum import TerrainCurriculum
from prior_common.terrain.geometry import distance_to_edges, edge_distance, heights_from_boxes, terrain_edges
from prior_common.terrain.grid import TerrainGrid
from prior_common.terrain.tiles import GENERATORS, UNUSED_SLOT_POS, Tile

__all__ = [
    "GENERATORS",
    "TERRAIN_KINDS",
    "UNUSED_SLOT_POS",
    "TerrainConfig",
    "TerrainCurriculum",
    "TerrainGrid",
    "Tile",
    "distance_to_edges",
    "edge_distance",
    "heights_from_boxes",
    "terrain_edges",
]
