"""The warehouse itself: the grid and its maps, distance fields, driving geometry, and motion (PIBT).

Nothing here knows of agents, layers, policies or the model: the layout is built from the config, is
immutable once built and is shared by every model of the same warehouse.
"""
