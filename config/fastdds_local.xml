<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS participant defaults for process graphs on one host (the demo and the test
  suite set FASTRTPS_DEFAULT_PROFILES_FILE to this file unless one is set already).

  With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a node that starts after another one
  is sometimes heard only at the other's next periodic participant announcement: every
  3 s by default (docs/development.md, "Discovery on one host"). Announcing every
  0.25 s bounds that wait; the lease (20 s) is unchanged, so a participant that dies is
  dropped as late as before.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="cbf_filter_local" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>250000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
