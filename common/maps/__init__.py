"""Load a map of either kind (wallsim vector YAML or ROS map_server image) into a WorldMap.

The kind is chosen by content: a YAML mapping with an ``image`` key is a map_server map,
anything else a vector map. Both formats are described in maps/README.md. Every bad input
raises ``WallsimError(path, "field: what is wrong")`` with a one-line message.

    world_map.py  the WorldMap type and wall identities
    schema.py     the files' schemas and the error wording
    vector.py     the vector YAML format
    image.py      the map_server image tracer
"""

from __future__ import annotations

from pathlib import Path

from common.maps.image import occupancy_segments
from common.maps.schema import IMAGE_FIELD_WORDS, ImageMapSpec, VectorMapSpec
from common.maps.schema import decode_spec, parse_yaml, read_bytes
from common.maps.world_map import WorldMap, connected_walls


def load_map(path: str | Path) -> WorldMap:
    """Load a vector or map_server map; raise WallsimError naming the bad field."""
    from common.maps.image import image_map
    from common.maps.vector import vector_map

    path = Path(path)
    data = read_bytes(path)
    document = parse_yaml(path, data)
    if "image" in document:
        return image_map(path, decode_spec(path, data, document, ImageMapSpec, IMAGE_FIELD_WORDS))
    return vector_map(path, decode_spec(path, data, document, VectorMapSpec))


__all__ = ["WorldMap", "load_map", "connected_walls", "occupancy_segments"]
