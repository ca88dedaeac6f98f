"""Moved to ``lgpmarl.studies.policies``; the old name keeps working, with a notice."""

from lgpmarl.studies import moved

moved("lgpmarl.policies", "lgpmarl.studies.policies", __name__ == "__main__")
if __name__ != "__main__":
    from lgpmarl.studies.policies import *  # noqa: E402, F403
