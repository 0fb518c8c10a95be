# python recipes/show_task.py [task=all|cube-single|cube-triple|scene-direct|scene-composite] ...
task: all
image_size: 224   # render size in pixels (16..1024)
look: faithful    # faithful: shadows + 4x multisampling (stable-worldmodel look); fast: neither, ~4x cheaper
episode: 0        # which episode of the task's default test suite to show
