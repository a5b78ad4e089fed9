"""Options shared by several ``fjedr`` commands."""
from __future__ import annotations

from ..core.argtypes import positive_float

__all__ = ["DEFAULT_PLANT", "DEFAULT_CONTROLLER", "CONTROLLER_HELP", "add_plant_fmu_arguments", "add_run_arguments"]

DEFAULT_PLANT = "single_link_rig"
DEFAULT_CONTROLLER = "fat"
"""The controller every command uses unless told otherwise: the plant's tuned FAT preset (models/<plant>.fat.toml)."""
CONTROLLER_HELP = ("fat (the plant's tuned model-free FAT preset, zero initial weights) | fat_priors (the comparison "
                   "preset with initial weights from the nominal model) | paper (the paper's gains, eqs. 39-40) "
                   "| baseline (P-PI cascade) | lqg (model-based peer: discrete LQG from the nominal model, docs/lqg.md) "
                   f"| TOML file (default: {DEFAULT_CONTROLLER})")


def add_plant_fmu_arguments(ap) -> None:
    """``--plant-fmu`` and ``--map``: ``fjedr analyze``, ``fjedr tune`` and ``fjedr campaign`` on a plant FMU."""
    ap.add_argument("--plant-fmu", default=None, metavar="FMU",
                    help="a plant FMU with its own names (needs --map unless it uses fjedr's names): "
                         "see docs/foreign_plants.md")
    ap.add_argument("--map", default=None, metavar="FILE", help="port map TOML of --plant-fmu")


def add_run_arguments(ap) -> None:
    """``--stop-time`` and ``--ts`` (positive seconds): ``fjedr simulate``, ``fjedr reproduce`` and ``fjedr analyze``."""
    ap.add_argument("--stop-time", type=positive_float, default=20.0, help="run length in s (default: 20)")
    ap.add_argument("--ts", type=positive_float, default=0.01, help="controller sample time in s (default: 0.01)")
