<?xml version="1.0" encoding="UTF-8" ?>
<!-- With ROTOR_TWIN_NETWORK=ros (ROS's own discovery range, the builtin transports): only faster
     participant discovery (without it about one start in three waits for the next periodic
     announcement, about 3 s). The loopback default is fastdds_localhost.xml. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="rotor_twin_network" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
