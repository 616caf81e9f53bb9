"""Scenario files the tests share: the smallest valid one, to change a field at a time."""

#: The smallest valid scenario: one wall, a two-keyframe plan, one L2 condition.
MINIMAL = """
name = "tiny"
dt = 0.05
duration = 2.0
[start]
position = [0.0, 0.0]
[[barriers]]
type = "half_space"
normal = [0.0, -1.0]
offset = 4.0
[plan]
times = [0.0, 1.0]
velocity = [[0.0, 0.0], [0.0, 1.0]]
[[conditions]]
method = "l2"
"""
