"""Fixed 6-DoF station arm (UR5e class) with the shared parallel gripper.

``model.build()`` / ``model.ArmRobot`` for the scene and env, ``controller.ArmIK`` for
Cartesian IK (mink), ``skills.PickPlaceSkill`` for scripted pick-and-place.
"""
