"""Input and output: scenarios, gain files, package resources, results, logs, metrics,
recordings and figures. Never imports the task, the builder or the CLI."""
