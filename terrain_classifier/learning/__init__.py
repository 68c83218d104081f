"""The learning half: experiment config, one trainer, semi-supervised stack, protocols, model zoo,
cross-validation, tables and figures. Only the offline tools import it (and torch with it)."""
