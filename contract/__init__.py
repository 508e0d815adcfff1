"""The wire contracts every side reads: CAN frames, gain-set document, Zenoh keys and messages.

Versions: CAN ``modal-pid/can/1`` (``frames``, ``pid_loop.dbc``), gain set
``modal-pid/gainset/1`` (``gainset.SCHEMA``), Zenoh ``modal-pid/zenoh/1`` (``keys``,
``messages``). Standard library only, so the local unit may import it.
"""
