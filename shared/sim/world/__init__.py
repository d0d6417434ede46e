"""The wire-frame world (DESIGN §3): a seeded indoor space of 3D line segments and opaque faces.

A space of 20 m x 15 m x 2.5 m (world frame: x east, y north, z up; origin at the south-west
floor corner). An east-west corridor crosses it; rooms lie south and north of it, each with a
doorway into the corridor and sometimes one into its neighbour. Walls are 0.1 m thick solids,
so both faces carry edges (floor and ceiling junctions, room corners, door jambs and heads,
architraves). Rooms hold furniture of a kind that depends on the room (desks with monitors
and chairs, bookcases with shelf boards and books, filing cabinets, cupboards, wall
cabinets, benches, cardboard boxes), the walls hold items (posters, windows with mullions,
whiteboards, noticeboards, clocks, radiators, switches), floors and ceilings their panel
edges and the ceilings light fittings.

Layout for whoever lays a path through it (`World.rooms`, `World.doors`):

- `rooms[0]` is the corridor; the others are rooms. Each `Room` is the axis-aligned free
  interior between its walls' inner faces (m).
- Furniture stands against the walls, within `FURNITURE_BAND_M` of them; a disc of radius
  `CENTRE_FREE_M` around each room's centre, a zone `DOOR_FREE_M` deep in front of each side
  of every doorway, and the corridor's middle band (all but `CORRIDOR_BAND_M` at either wall)
  are always free, so room centres, doorways and the corridor centre line join up.
- A `Door` is a doorway: its centre on the wall's mid-plane (floor level), its width, and
  `normal_rad`, the direction across the wall from `rooms[0]` into `rooms[1]`.

The free-space description is an occupancy grid at robot height (walls and furniture
footprints; doorways are free): `occupancy[i, j]` covers x in origin_x + [j, j+1) * res and
y in origin_y + [i, i+1) * res (row = y, so `imshow(origin="lower")` draws the floor plan).

Everything is drawn from `np.random.default_rng(seed)`: one seed gives identical arrays.

The package, one module per part: :mod:`~shared.sim.world.builder` (dimensions, segment kinds,
the builder), :mod:`~shared.sim.world.layout` (corridor, rooms, walls, doorways),
:mod:`~shared.sim.world.furniture`, :mod:`~shared.sim.world.wall_items` (wall items, floors,
ceilings), :mod:`~shared.sim.world.faces` (faces and occlusion), :mod:`~shared.sim.world.occupancy`
(the grid) and :mod:`~shared.sim.world.generate` (`World`, :func:`generate_world`). The names
other code uses are re-exported here.
"""

from shared.sim.world.builder import (
    CEILING,
    CENTRE_FREE_M,
    CORRIDOR_BAND_M,
    DEPTH_M,
    DOOR_FREE_M,
    DOOR_HEIGHT_M,
    FLOOR,
    FURNITURE,
    FURNITURE_BAND_M,
    GRID_RESOLUTION_M,
    HEIGHT_M,
    SEGMENT_KINDS,
    WALL,
    WALL_ITEM,
    WALL_M,
    WIDTH_M,
)
from shared.sim.world.generate import World, generate_world
from shared.sim.world.layout import Door, Room

__all__ = [
    "CEILING",
    "CENTRE_FREE_M",
    "CORRIDOR_BAND_M",
    "DEPTH_M",
    "DOOR_FREE_M",
    "DOOR_HEIGHT_M",
    "FLOOR",
    "FURNITURE",
    "FURNITURE_BAND_M",
    "GRID_RESOLUTION_M",
    "HEIGHT_M",
    "SEGMENT_KINDS",
    "WALL",
    "WALL_ITEM",
    "WALL_M",
    "WIDTH_M",
    "Door",
    "Room",
    "World",
    "generate_world",
]
