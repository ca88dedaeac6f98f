"""Moved to ``lgpmarl.studies.gp_compare``; the old name keeps working, with a notice."""

from lgpmarl.studies import moved

moved("lgpmarl.gp.compare", "lgpmarl.studies.gp_compare", __name__ == "__main__")
if __name__ != "__main__":
    from lgpmarl.studies.gp_compare import *  # noqa: E402, F403
