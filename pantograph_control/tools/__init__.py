"""Tools: the study, tuning, report, recording, launcher and the simulation command line."""
