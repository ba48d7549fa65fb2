"""Scene layouts: where each named placement region lies (this project's own geometry).

One module per scene family; ``LAYOUTS`` maps a LIBERO scene name to its layout.
"""

from vlcp_gym.layouts import kitchen, living_room, study, tabletop
from vlcp_gym.layouts.floor import FLOOR
from vlcp_gym.scene import SceneLayout

LAYOUTS: dict[str, SceneLayout] = {
    layout.name: layout for layout in [FLOOR, *living_room.LAYOUTS, *kitchen.LAYOUTS, *study.LAYOUTS, *tabletop.LAYOUTS]
}
