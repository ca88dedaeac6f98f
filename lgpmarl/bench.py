"""Moved to ``lgpmarl.studies.bench``; the old name keeps working, with a notice."""

from lgpmarl.studies import moved

moved("lgpmarl.bench", "lgpmarl.studies.bench", __name__ == "__main__")
if __name__ != "__main__":
    from lgpmarl.studies.bench import *  # noqa: E402, F403
