"""Scripted experts: one per service task, acting only through the robots' actuators."""
