# rosdep keys of cbf_filter that the official rosdistro does not define
# (checked against ros/rosdistro rosdep/*.yaml on 2026-12-15; see
# official_keys.txt for the keys that are there). Each resolves to the pip
# package of the same library; requirements.txt pins the tested versions.
#
# Register this file once, then update rosdep (from the workspace root):
#   echo "yaml file://$PWD/src/cbf_filter/rosdep/cbf_filter.yaml" | \
#     sudo tee /etc/ros/rosdep/sources.list.d/50-cbf-filter.list && rosdep update
python3-clarabel-pip:
  debian:
    pip:
      packages: [clarabel]
  ubuntu:
    pip:
      packages: [clarabel]
python3-osqp-pip:
  debian:
    pip:
      packages: [osqp]
  ubuntu:
    pip:
      packages: [osqp]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-mcap-ros2-support-pip:
  debian:
    pip:
      packages: [mcap-ros2-support]
  ubuntu:
    pip:
      packages: [mcap-ros2-support]
