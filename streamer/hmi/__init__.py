"""``cfstream hmi``: the operator's web page, a server of its own beside the daemon."""
