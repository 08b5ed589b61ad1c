"""Emulated CAN nodes of the cell: six CiA 402 servo drives and the welding power source.

``drive`` (with ``cia402`` and ``servo``), ``wps``, the shared frame plumbing
(``base``, ``nmt``), fault injection (``faults``) and the runners
(``runner``: lockstep on an in-process bus, or threads on a real bus).
Conventions and decisions: ``docs/canbus.md``, section "Nodes".
"""
