"""The ``cfstream`` command line: one module per verb, and the arguments they share."""
