"""The wire contracts every side reads: CAN frames, gain-set document, Zenoh keys.

Versions: CAN ``modal-pid/can/1`` (``frames``, ``pid_loop.dbc``), gain set
``modal-pid/gainset/1`` (``gainset``), Zenoh ``modal-pid/zenoh/1`` (``keys``).
Standard library only, so the local unit may import it.
"""
CAN_VERSION = "modal-pid/can/1"
GAINSET_VERSION = "modal-pid/gainset/1"
ZENOH_VERSION = "modal-pid/zenoh/1"
