<?xml version="1.0" encoding="UTF-8" ?>
<!-- The default Fast DDS profile of one-host runs (runners' transport "udp", see docs/ros.md,
     "Timing and performance"): every sample crosses UDP on 127.0.0.1, nothing goes through
     shared memory.
     - With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps adds a shared-memory transport
       to whatever the profile lists; it still creates its segment, but a transport is only used
       to reach locators a participant announces, and these lists announce UDP on 127.0.0.1 only
       (default and discovery unicast), so no shared-memory port is ever opened: a killed
       process leaves no port for its writers to block on, a restarted one none to fail on.
     - The UDP transport is whitelisted to 127.0.0.1: no traffic on any other interface.
     - The transport's reception threads run at SCHED_FIFO priority (default_reception_threads):
       at normal priority a CPU burner next to the network starved the relay's receive thread
       for up to a second and its socket (4 MB asked, the machine's rmem_max: 8 MB of kernel
       accounting, ~6 000 datagrams) overflowed: 3 700-4 600 samples lost in 2 of 6 runs of
       10 s; at priority 8 the socket queue stays below a few datagrams.
     - 4 MB socket buffers (a descheduled reader must not lose a burst); writer heartbeats every
       10 ms and immediate NACK responses, as in fastdds_tcopc.xml.
     fastdds_tcopc.xml is the shared-memory profile (transport "shm"). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>tcopc_udp_lo</transport_id>
      <type>UDPv4</type>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
      <!-- initial announcements to the ports of participant ids 0..31 (as the UDP
           transport rmw_fastrtps adds in LOCALHOST mode): a run has 7 or more -->
      <maxInitialPeersRange>32</maxInitialPeersRange>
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
  <participant profile_name="tcopc_participant_localhost_udp" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>tcopc_udp_lo</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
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
      <defaultUnicastLocatorList>
        <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
      </defaultUnicastLocatorList>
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
        <metatrafficUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </metatrafficUnicastLocatorList>
      </builtin>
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
