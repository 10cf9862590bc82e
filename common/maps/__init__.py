"""Load a map of either kind (wallsim vector YAML or ROS map_server image) into a WorldMap.

The kind is chosen by content: a YAML mapping with an ``image`` key is a map_server map,
anything else a vector map. Both formats are described in maps/README.md. Every bad input
raises ``WallsimError(path, "field: what is wrong")`` with a one-line message, and so does
a map over one of the limits of ``MapLimits`` (limits.py).

    world_map.py  the WorldMap type and wall identities
    schema.py     the files' schemas and the error wording
    limits.py     what a map may cost to load
    vector.py     the vector YAML format
    image.py      the map_server image tracer
    outline.py    chains of outline runs and their simplification
    raster.py     whole-image passes: runs, regions, clearance
    grid.py       the occupancy grid placement consults
"""

from __future__ import annotations

from pathlib import Path

from common.maps.grid import OccupancyGrid
from common.maps.image import occupancy_segments
from common.maps.limits import MapLimits
from common.maps.schema import IMAGE_FIELD_WORDS, ImageMapSpec, VectorMapSpec
from common.maps.schema import decode_spec, parse_yaml, read_bytes
from common.maps.world_map import WorldMap, connected_walls


def load_map(path: str | Path, limits: MapLimits | None = None, *,
             min_speck: int | None = None) -> WorldMap:
    """Load a vector or map_server map; raise WallsimError naming the bad field.

    ``limits``: None reads them from WALLSIM_MAP_LIMITS (else the defaults). ``min_speck``
    overrides an image map's ``min_speck`` key.
    """
    from common.maps.image import image_map
    from common.maps.vector import vector_map

    path = Path(path)
    limits = limits or MapLimits.from_environment()
    data = read_bytes(path)
    document = parse_yaml(path, data, limits.yaml_nodes)
    if "image" in document:
        spec = decode_spec(path, document, ImageMapSpec, IMAGE_FIELD_WORDS)
        return image_map(path, spec, limits, min_speck)
    return vector_map(path, decode_spec(path, document, VectorMapSpec), limits)


__all__ = ["WorldMap", "MapLimits", "OccupancyGrid", "load_map", "connected_walls",
           "occupancy_segments"]
