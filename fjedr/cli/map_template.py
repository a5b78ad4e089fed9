"""``fjedr map-template PLANT.fmu``: a port map to fill in for a plant FMU with its own names (:mod:`fjedr.fmi.portmap`)."""
from __future__ import annotations

from ..fmi.portmap import read_description, template

__all__ = ["add_arguments", "cmd_map_template"]


def add_arguments(mp) -> None:
    """The argument of ``fjedr map-template``."""
    mp.add_argument("fmu", help="the plant FMU")


def cmd_map_template(args) -> int:
    """``fjedr map-template PLANT.fmu``: print a port map to fill in (stdout)."""
    print(template(read_description(args.fmu)))
    return 0
