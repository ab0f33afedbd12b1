"""Editor tooling: the formatter (``format``), the symbol index (``symbols``) and the language server (``lsp``).

May import the API, the driver and everything below them; nothing imports the editor but the CLI.
"""
