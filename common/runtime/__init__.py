"""Process plumbing: config files, durable files and run folders, logs, locks, lifecycle and CPU accounting."""
