"""Benchmarks behind ``ffusion bench NAME``.

One module per benchmark (:mod:`.render`, :mod:`.frontend`, :mod:`.slam`, :mod:`.viz`)
and the report writer (:mod:`.report`: JSON, and markdown tables into a marked section
of a page the user names with ``--table``).
"""
