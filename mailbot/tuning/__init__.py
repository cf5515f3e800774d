"""Tuning the wall-follow gains in the simulator (``mailbot tune``, issue 5).

``scenarios`` drives the curvature law of :mod:`trees.motion` through a fixed set of short runs
along a straight wall; ``scoring`` turns a run into ITAE, penalties and step-response figures;
``search`` runs differential evolution over the gains within a time budget; ``plot`` draws the
step responses. docs/tuning.md describes the method and the figures of the shipped run.
"""
