"""The PC-side edges of the wire, shared by unit, plant and supervisor processes.

``can_bus`` opens and logs python-can buses, ``zenoh_session`` opens Zenoh sessions
(loopback, multicast off), ``keyfile`` reads HMAC keys, ``dbc`` builds the DBC file of
:mod:`contract.frames`. The chip's code (``local_unit.loop``, ``local_unit.unit``) never
imports this package: only the processes around it do.
"""
