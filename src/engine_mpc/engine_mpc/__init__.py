"""The application: the `engine-mpc` umbrella command, the main job (`run`), the comparison
(`compare`), the pipeline (`reproduce`), the bench registry, and the launch and config files."""
