<?xml version="1.0" encoding="UTF-8" ?>
<!-- fastdds_tcopc.xml with a 100 ms shared-memory port health check instead of 1 s, for runs in
     which processes are killed (see docs/ros.md, "Transport tuning"): when a process is
     SIGKILLed, the writers that were sending to its port block in that check; with 1 s a killed
     follower stalled the relay ~2 s (every link late) in half of the fault-test runs, with 100 ms
     < 0.1 s. The cost: a listener descheduled for more than 100 ms can be taken for dead, and its
     sender drops samples until it has re-opened the port (seen once under CI load: 0.3 s of one
     stream lost). Use it with FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE.

     Fast DDS tuning for the tcopc_ros network on one host (see docs/ros.md, "Transport").
     Used by the runners through FASTDDS_DEFAULT_PROFILES_FILE unless the user sets their own.
     - shared memory: larger segment and port queue, so a briefly descheduled reader does
       not overflow its port (an overflow costs a reliable-protocol repair, i.e. a latency spike);
     - UDP restricted to loopback (the project's traffic never leaves the host);
     - writer heartbeats every 10 ms and fast NACK responses: a lost sample is repaired in
       milliseconds, not after the default period. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>tcopc_shm</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
      <port_queue_capacity>16384</port_queue_capacity>
      <healthy_check_timeout_ms>100</healthy_check_timeout_ms>
      <!-- reception threads: SCHED_FIFO 8, below every loop of the default rt priorities
           (hub 12, relay 11, nodes 10, recorder 9), above every normal process (see
           docs/ros.md, "Timing and performance"; the runners rewrite it for other
           rt priority values) -->
      <default_reception_threads>
        <scheduling_policy>1</scheduling_policy>
        <priority>8</priority>
      </default_reception_threads>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>tcopc_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
      <!-- reception threads: SCHED_FIFO 8, below every loop of the default rt priorities
           (hub 12, relay 11, nodes 10, recorder 9), above every normal process (see
           docs/ros.md, "Timing and performance"; the runners rewrite it for other
           rt priority values) -->
      <default_reception_threads>
        <scheduling_policy>1</scheduling_policy>
        <priority>8</priority>
      </default_reception_threads>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="tcopc_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>tcopc_shm</transport_id>
        <transport_id>tcopc_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <!-- participant announcements every 250 ms instead of 3 s: a participant learns
             of another that started after it only from that one's announcements, so a
             restarted follower waited up to 3 s to hear the relay (8 of 20 kills > 1 s) -->
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>250000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
      <!-- discovery and protocol timing (heartbeats, announcements) and the sender of the
           builtin (discovery) writers: SCHED_FIFO 8 like the reception threads, so a
           CPU burner cannot delay the discovery of a restarted process -->
      <timed_events_thread>
        <scheduling_policy>1</scheduling_policy>
        <priority>8</priority>
      </timed_events_thread>
      <builtin_controllers_sender_thread>
        <scheduling_policy>1</scheduling_policy>
        <priority>8</priority>
      </builtin_controllers_sender_thread>
    </rtps>
  </participant>
  <data_writer profile_name="tcopc_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>10000000</nanosec>
      </heartbeatPeriod>
      <nackResponseDelay>
        <sec>0</sec>
        <nanosec>0</nanosec>
      </nackResponseDelay>
    </times>
  </data_writer>
  <data_reader profile_name="tcopc_reader" is_default_profile="true">
    <times>
      <heartbeatResponseDelay>
        <sec>0</sec>
        <nanosec>0</nanosec>
      </heartbeatResponseDelay>
    </times>
  </data_reader>
</profiles>
