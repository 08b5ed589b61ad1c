"""Classic CANopen (CiA 301/402) for the emulated nodes: object dictionaries as data, SDO server, EDS.

``od``: the object model; ``dictionaries``: the drive's and the power source's
dictionaries; ``sdo``: the SDO server and the node's live object values;
``eds``: EDS generation (``python3 -m canbus.canopen.eds`` writes dbc/*.eds);
``node``: NMT slave, heartbeat and SDO of one node. See docs/canopen.md.
"""
