"""``mailbot dash``, the operator's terminal dashboard (Textual): docs/dashboard.md.

``model`` holds what is known of each robot, built only from its messages; ``sources`` (the
broker), ``sim_source`` (an in-process simulated service) and ``replay`` (a record) feed it;
``panels`` and ``screens`` show it; ``app`` ties them together.
"""
