"""`python -m cyboracket_console` runs the CLI."""
import sys

from cyboracket_console.cli import main

sys.exit(main())
