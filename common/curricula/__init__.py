"""The teacher's curricula (manual schedules and Teacher-Student bandits), transport-free."""
