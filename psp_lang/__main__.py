"""`python -m psp_lang` is `pspc`."""

from .cli import main

main(prog_name="pspc")
