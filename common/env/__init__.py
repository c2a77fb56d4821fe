"""The household environment: rooms, furniture, objects, missions, the subtask grid, the observation encoding and the tokenizer."""
