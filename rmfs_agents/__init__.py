"""rmfs-agents."""
