"""Studies: experiments that run the library and write results (each a ``python -m`` module and a make target)."""
