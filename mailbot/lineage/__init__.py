"""The lineage's control laws, re-implemented as its teams wrote them, to run beside ours.

Each module is one of the lineage's nodes, translated from its ROS 2 code (Em-kale and SteveWick
``carleton-mail-delivery-robot``, described in ``../shared/research/seed-lineage.md``) with its
bugs kept and every deviation named in the module. None is tuned. ``harness`` runs any of them on
the simulated Create 2 with the lineage's timing; ``mailbot bench lineage`` compares them with
ours (docs/lineage.md).
"""
