"""Classic CANopen (CiA 301/402) for the emulated nodes: object dictionaries as data, SDO, NMT, PDO, EDS.

``od``: the object model; ``dictionaries``: the drive's and the power source's
dictionaries; ``sdo``: the SDO server and the node's live object values;
``eds``: EDS generation (``python3 -m canbus.canopen.eds`` writes dbc/*.eds);
``pdo``: synchronous PDOs; ``node``: NMT slave, heartbeat, SDO and PDOs of one
node; ``drive``: the CiA 402 objects on the FD drive's state machine. See
docs/canopen.md.
"""
