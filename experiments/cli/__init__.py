"""The ``wmrlab`` command line: the parser, shared options, one module per command."""
