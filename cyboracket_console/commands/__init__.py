"""Subcommands of the `cyboracket` CLI, one module each with `register(subparsers)`."""
