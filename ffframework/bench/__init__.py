"""Benchmarks behind ``ffusion bench NAME``.

One module per benchmark (:mod:`.render`, :mod:`.frontend`, :mod:`.slam`, :mod:`.viz`)
and the report writer (:mod:`.report`: JSON plus a marked section of
``docs/benchmarks.md``).
"""
