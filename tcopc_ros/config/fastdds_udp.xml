<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of multi-host runs (run_network with "hosts netns", and deployments over
     several machines, see docs/deploy.md): UDPv4 only, no shared-memory transport, so every
     sample crosses the network; with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET rmw_fastrtps adds no
     transport of its own. Writer heartbeats every 10 ms and immediate NACK responses, as in
     fastdds_tcopc.xml (they matter only for reliable readers: hub/state, relay/log, run/info). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>tcopc_udp</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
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
  <participant profile_name="tcopc_participant_udp" is_default_profile="true">
    <rtps>
      <userTransports>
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
