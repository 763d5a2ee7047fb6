"""Coach mode: live scoring against a reference, and the trainer rig."""
