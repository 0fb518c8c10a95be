# python recipes/report.py runs='[DIR, DIR, ...]'   (evaluation run dirs or multirun sweep dirs)
runs: ???
