"""Controller design from the component data: the engine's optimal area and the APU line
(the firmware's tables are generated from them; the rig and the tests use them too)."""

from pyhil.design.apu import ApuLine, apu_line
from pyhil.design.area import OptimalArea, optimal_area

__all__ = ["ApuLine", "OptimalArea", "apu_line", "optimal_area"]
