"""Training algorithms: `imitation` (behavioural cloning, DAgger) and, later, `ppo`."""
