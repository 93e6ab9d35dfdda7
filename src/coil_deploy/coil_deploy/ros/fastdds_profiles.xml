<?xml version="1.0" encoding="UTF-8" ?>
<!--
  coil_deploy's Fast DDS defaults (ros/qos.py, dds_profiles_file): loaded through
  FASTRTPS_DEFAULT_PROFILES_FILE by every process of the graph unless the user names a
  file of their own. Two changes from Fast DDS's defaults.

  A participant announces itself 30 times at 100 ms when it starts (3 s) instead of 5
  times (0.5 s). The graph's processes start together on two cores, and a participant
  whose first announcements were over before another participant existed was found by it
  only at its next periodic announcement, 3 s later: the orchestrator saw two of six
  nodes' lifecycle services at once and the other four 2.6 s later (measured; with 30:
  all six within 0.45 s, a separate-process start-up 2.3 s shorter).

  A reliable writer announces what it holds (heartbeat) every 50 ms instead of every 3 s. A lockstep sample lost on its
  way (a reader stalled on a loaded machine, its receive queue full) is repaired only
  when the reader learns of it: from the next sample, which lockstep does not send until it
  arrives, or from the writer's next heartbeat. With 3 s, one lost sample held a
  writer-reader pair for 1-2 s (the soak's unexpected breaks, README). QoS policies are
  still the ROS ones (rmw_fastrtps sets them over these profiles).

  With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ros/qos.py loads
  fastdds_profiles_localhost.xml instead: these two changes and loopback UDP for user
  data (no shared-memory ports).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="coil_deploy_participant" is_default_profile="true">
    <rtps>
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
