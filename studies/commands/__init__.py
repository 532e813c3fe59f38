"""One module per command, each with ``register(subparsers)``; :data:`COMMANDS` lists them."""

from __future__ import annotations

from studies.commands import align, compare, inverse_dynamics, plan, study, verify

#: Command modules, in the order ``--help`` lists them.
COMMANDS = [inverse_dynamics, compare, study, plan, verify, align]
