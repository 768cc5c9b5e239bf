"""Tray courier (BellaBot-class delivery robot), differential drive.

``model.build()`` / ``model.CourierRobot`` for the scene and env, ``controller`` for the
occupancy grid, A*, path tracking and docking, ``skills.GoToSkill`` / ``skills.DockSkill``.
"""
