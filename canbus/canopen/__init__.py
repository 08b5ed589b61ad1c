"""Classic CANopen (CiA 301/402) for the emulated nodes: object dictionaries as data, SDO, NMT, PDO, EDS.

``od``: the object model; ``dictionaries``: the drive's and the power source's
dictionaries; ``sdo``: the SDO server and the node's live object values;
``eds``: EDS generation (``python3 -m canbus.canopen.eds`` writes dbc/*.eds);
``pdo``: synchronous PDOs; ``node``: NMT slave, heartbeat, SDO, PDOs and EMCY of one
node; ``drive``: the CiA 402 CSP drive on the FD drive's axis; ``wps``: the power
source's sequence on its manufacturer objects; ``serve``: the nodes on a bus and
their PDO schedule. See docs/canopen.md.
"""
