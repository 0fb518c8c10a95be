# python recipes/make_suite.py task=cube-single [episodes=50 seed=1000 out=PATH]
task: cube-single
episodes: 50      # the paper evaluates 50 held-out episodes per task
seed: 1000        # worlddp.envs.DEFAULT_SUITE_SEED gives the default test suite
out: null         # manifest path; null writes <run dir>/<task>.json
