"""`python -m psp_lang` is `pspc`."""

from ._entry import main

if __name__ == "__main__":
    main()
