"""Moved to ``lgpmarl.studies.figures``; the old name keeps working, with a notice."""

from lgpmarl.studies import moved

moved("lgpmarl.figures", "lgpmarl.studies.figures", __name__ == "__main__")
if __name__ != "__main__":
    from lgpmarl.studies.figures import *  # noqa: E402, F403
