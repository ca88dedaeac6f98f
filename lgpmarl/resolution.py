"""Moved to ``lgpmarl.studies.resolution``; the old name keeps working, with a notice."""

from lgpmarl.studies import moved

moved("lgpmarl.resolution", "lgpmarl.studies.resolution", __name__ == "__main__")
if __name__ != "__main__":
    from lgpmarl.studies.resolution import *  # noqa: E402, F403
