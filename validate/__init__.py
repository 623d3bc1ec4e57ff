"""The validation harness: every trajectory through every model, compared, gated, reported.

`python -m validate` (= `make validate`) and `tripteron-rps validate` are the entry point; see
`validate.__main__`. A researcher's own models enter through `validate.models` (``--model``,
``--table``). The harness imports the library; the library never imports the harness (the CLI
hands `tripteron-rps validate` over to it).
"""
