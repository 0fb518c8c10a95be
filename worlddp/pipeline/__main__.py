"""``python -m worlddp.pipeline [experiment=...] [dry_run=true]``: the pipeline recipe, from anywhere."""

from worlddp.recipes.pipeline import main

if __name__ == "__main__":
    main()
