<?xml version="1.0" encoding="UTF-8"?>
<!-- flycam Fast DDS profile (env.sh points FASTRTPS_DEFAULT_PROFILES_FILE here).
     1. User data over UDPv4 on the loopback address only: every reader and writer announces the one
        unicast locator 127.0.0.1, so no data goes through the shared-memory transport (which
        rmw_fastrtps adds itself with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST). A process restarted
        after a SIGKILL gets the killed one's participant id and ports; on shared memory it could then
        be matched and never fed (eProsima/Fast-DDS#5053, #2811), on UDP the kernel frees a dead
        process's socket (docs/RELIABILITY.md). Cost: docs/PERFORMANCE.md, section 12.
     2. More initial discovery announcements so that 13+ local processes match quickly and without
        the ~5 s outliers seen with the defaults.
     Discovery stays as ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST makes it (no multicast, the peer 127.0.0.1). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="flycam_participant" is_default_profile="true">
    <rtps>
      <defaultUnicastLocatorList>
        <locator>
          <udpv4>
            <address>127.0.0.1</address>
          </udpv4>
        </locator>
      </defaultUnicastLocatorList>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>30</count>
            <period>
              <sec>0</sec>
              <nanosec>100000000</nanosec>
            </period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
