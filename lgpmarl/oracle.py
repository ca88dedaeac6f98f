"""Moved to ``lgpmarl.studies.oracle``; the old name keeps working, with a notice."""

from lgpmarl.studies import moved

moved("lgpmarl.oracle", "lgpmarl.studies.oracle", __name__ == "__main__")
if __name__ != "__main__":
    from lgpmarl.studies.oracle import *  # noqa: E402, F403
