"""Fault injection from outside the product: a loopback TCP proxy that cuts connections (the reliability
benchmark puts it between ``lytro_driver`` and ``lytro_emulator``)."""

from glassloc_sim.faults.tcp_proxy import CuttingProxy

__all__ = ["CuttingProxy"]
