"""Parametric watertight glassware (the paper's five test objects), table, tray and tabletop texture."""

from glassloc_sim.glassware.objects import (
    GLASS_IOR,
    OBJECT_NAMES,
    GlassObject,
    Table,
    Tray,
    UnknownObjectError,
    make_object,
    table_texture,
)

__all__ = [
    "GLASS_IOR",
    "OBJECT_NAMES",
    "GlassObject",
    "Table",
    "Tray",
    "UnknownObjectError",
    "make_object",
    "table_texture",
]
