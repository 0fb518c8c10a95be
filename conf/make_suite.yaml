# python recipes/make_suite.py task=cube-single [suite=trajectory|layout episodes=50 seed=... out=PATH]
task: cube-single
suite: trajectory # trajectory: held-out oracle play, frame -> the state `offset` steps later | layout: random layouts
episodes: 50      # the paper evaluates 50 held-out episodes per task
seed: null        # layout: the generator's seed (null: 1000, the default test suite); trajectory: the start frames' (null: 0)
play_seed: null   # trajectory: the play episodes' collection seed (null: 10007, the test suites'; another: a validation suite)
offset: null      # trajectory: steps from start to goal (null: the task's, 100 / 300 / 100 / 200)
out: null         # manifest path; null writes <run dir>/<task>-<suite>.json
