<?xml version="1.0" encoding="UTF-8" ?>
<!--
  coil_deploy's Fast DDS defaults when DDS stays on this machine
  (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, as every script and test here sets it): those
  of fastdds_profiles.xml (30 start-up announcements, a 50 ms reliable heartbeat; the two
  files differ only in the locator list below, test_middleware_choices.py) plus one.
  ros/qos.py use_dds_profiles picks this file for LOCALHOST and the other for any wider
  range (a graph spread over containers or hosts must not announce 127.0.0.1).

  User data travels over UDP on the loopback interface, not through shared memory: each
  participant announces 127.0.0.1 as its one unicast locator, so its readers get no
  shared-memory port. With LOCALHOST rmw_fastrtps installs its own shared-memory and UDPv4
  transports over any transport list a profile gives, but the locators a participant
  announces are still the profile's. The reason: a process killed while it pushed a sample
  into a reader's shared-memory port leaves that port's mutex locked, and every other
  writer into the port then blocks in publish for Fast DDS's 1 s lock timeout, with the
  GIL held (kill -9 of a flooding writer beside a second writer: shared memory 5 stalls
  of 1000-1001 ms in 80 kills, loopback UDP none in 62, worst publish 4.6 ms;
  bench/shm_stall.py, README "The post-kill stall").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="coil_deploy_participant" is_default_profile="true">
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
  <data_writer profile_name="coil_deploy_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
