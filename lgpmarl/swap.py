"""Moved to ``lgpmarl.studies.swap``; the old name keeps working, with a notice."""

from lgpmarl.studies import moved

moved("lgpmarl.swap", "lgpmarl.studies.swap", __name__ == "__main__")
if __name__ != "__main__":
    from lgpmarl.studies.swap import *  # noqa: E402, F403
