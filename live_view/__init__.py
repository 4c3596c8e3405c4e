"""Live views and recordings of a running robot: the browser dashboard, the Foxglove bridge, MCAP record and replay.

Each is a service with one Zenoh session, as thin as the others: it subscribes to the robot's keys
(``docs/protocol.md``), turns messages into what its viewer reads (:mod:`mrr_contract.channels`)
and, for the operator, forwards requests to the supervisor's agents and the simulated bus.
"""

__all__: list[str] = []
