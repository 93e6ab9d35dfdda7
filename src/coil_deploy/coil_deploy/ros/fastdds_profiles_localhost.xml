<?xml version="1.0" encoding="UTF-8" ?>
<!--
  coil_deploy's Fast DDS defaults when DDS stays on this machine
  (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, as every script and test here sets it): those
  of fastdds_profiles.xml (30 start-up announcements, a 50 ms reliable heartbeat) plus a
  loopback-only transport (test_middleware_choices.py checks that these are the only
  differences). ros/qos.py use_dds_profiles picks this file for LOCALHOST and the other
  for any wider range (a graph spread over containers or hosts must not announce
  127.0.0.1).

  The graph's participants have one transport, UDPv4 bound to 127.0.0.1, and no shared
  memory at all: discovery goes to 127.0.0.1 only (metatraffic unicast locator, initial
  peers, no multicast locator), user data as well (the one unicast locator). That is what
  rmw_fastrtps's LOCALHOST mode sets up, but without its shared-memory transport, which it
  adds over any transport list a profile gives: so use_dds_profiles, when it loads this
  file, hands rmw_fastrtps SYSTEM_DEFAULT ("take the profile as it is") and keeps the range
  asked for in COIL_DEPLOY_DISCOVERY_RANGE. Peers in LOCALHOST mode (ros2 topic echo, rqt,
  a bystander on Fast DDS's defaults) discover these participants and are discovered by
  them as before, over loopback UDP (tested).

  Why no shared memory, twice measured:
  * A writer pushing into a peer's shared-memory port takes that port's interprocess
    mutex without a timeout. A peer on normal scheduling (rqt, ros2 topic echo) that holds
    it while the realtime graph's SCHED_FIFO threads fill both CPUs stops the writer's
    publish() until it runs again: the plant's FBG publish waited 333 ms and the
    supervisor broke on sensor_stale, only ever with a bystander on Fast DDS's defaults
    (README "Bystanders and the soak", 2026-12-24). With UDP a slow peer only loses
    datagrams.
  * A process killed while it pushed a sample into a reader's shared-memory port leaves
    that port's mutex locked, and every other writer into the port then blocks in publish
    for Fast DDS's 1 s lock timeout, with the GIL held (kill -9 of a flooding writer beside
    a second writer: shared memory 5 stalls of 1000-1001 ms in 80 kills, loopback UDP none
    in 62, worst publish 4.6 ms; bench/shm_stall.py, README "The post-kill stall").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <!-- the one transport: UDPv4 on the loopback interface only (sockets bound to 127.0.0.1);
       32 participant slots probed on 127.0.0.1, as rmw_fastrtps's LOCALHOST mode does -->
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>coil_deploy_loopback_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="coil_deploy_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>coil_deploy_loopback_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <defaultUnicastLocatorList>
        <locator>
          <udpv4>
            <address>127.0.0.1</address>
          </udpv4>
        </locator>
      </defaultUnicastLocatorList>
      <builtin>
        <metatrafficUnicastLocatorList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator>
            <udpv4>
              <address>127.0.0.1</address>
            </udpv4>
          </locator>
        </initialPeersList>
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
