"""The supervisor: discovers module agents, aggregates their health, keeps the event history.

Its services arrive with the Zenoh issue; this package exists now so that the
distribution's layout (``module_agent``, ``sim_bus``, ``supervisor``, ``mrr_contract``)
is fixed from the start.
"""

__all__: list[str] = []
