"""The service-task library: :class:`~restaurant.tasks.base.TaskSpec` entries in an explicit registry.

Import ``restaurant.tasks.registry`` for ``TASKS`` / ``load``; nothing registers on import.
"""
