"""The ``mailbot`` CLI's verbs, one module each; each module's ``register`` adds its parser."""
