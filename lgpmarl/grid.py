"""Moved to ``lgpmarl.studies.reproduce``; the old name keeps working, with a notice."""

from lgpmarl.studies import moved

moved("lgpmarl.grid", "lgpmarl.studies.reproduce", __name__ == "__main__")
if __name__ != "__main__":
    from lgpmarl.studies.reproduce import *  # noqa: E402, F403
