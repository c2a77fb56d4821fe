"""The research tools: benchmarks, experiments, statistics and plots (the runtime is `services/`)."""
