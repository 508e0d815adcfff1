"""The fault campaign: ``python -m faults [--quick] [--json] [--rows 1,2,...] [--vm]``.

One row per fault of the reliability issue, each returning a :class:`faults.record.Result`
(cases tried, failures, what was lost, a verdict, notes), printed as one table:

 1. CAN fuzz (:mod:`faults.fuzz`)                 7. bad gain sets and floods (:mod:`faults.badsets`)
 2. ADC outages (:mod:`faults.outage`)            8. persistence under kill -9 (:mod:`faults.persist`)
 3. plant I/O node killed, restarted              9. transmit queue full (:mod:`faults.txfull`)
 4. unit killed, restarted from its store        10. soak, four loops in real time (:mod:`faults.soak`)
 5. vcan0 down and up under load                 11. field-log replay (:mod:`faults.replaylog`)
 6. pusher or port holder killed mid-push (:mod:`faults.midpush`)

Rows 3-5 need SocketCAN and processes (:mod:`faults.vmrows`): they run where vcan0 is up, and
with ``--vm`` inside the VM of ``scripts/vcan-vm.sh``. The oracles are written from the contract
and the paper, not from the unit's code (:mod:`faults.oracle`, :mod:`faults.model`).
See docs/reliability.md.
"""
