"""The ``vgd`` command line: one module per subcommand, each with ``add_parser`` and ``run``."""
