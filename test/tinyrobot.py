"""A one-joint robot for tests that need a geometry simple enough to work out
by hand (test_distance.py, test_filter.py)."""

# One revolute joint about z at the origin; the link carries a sphere of
# radius 0.1 at (0.5, 0, 0) and a 0.2 m cube at (-0.5, 0, 0).
TINY = """<?xml version="1.0"?>
<robot name="tiny">
  <link name="base"/>
  <link name="arm">
    <collision><origin xyz="0.5 0 0"/><geometry><sphere radius="0.1"/></geometry></collision>
    <collision><origin xyz="-0.5 0 0"/><geometry><box size="0.2 0.2 0.2"/></geometry></collision>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="1.0" effort="1"/>
  </joint>
</robot>
"""
