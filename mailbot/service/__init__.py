"""The headless service on the Pi (``mailbot run``): jobs kept in SQLite, the broker link, and the
loop that drives deliveries one after another (docs/service.md)."""
