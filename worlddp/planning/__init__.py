"""Planning in the latent space of the world model: the latent env (costs and planners come next)."""
