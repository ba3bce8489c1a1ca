<?xml version="1.0" encoding="UTF-8" ?>
<!--
  dsposer_ros default Fast DDS profile (Fast DDS 2.14, ROS 2 Jazzy): every participant talks UDPv4 on
  127.0.0.1 only. No shared memory, no multicast, no other interface. Used by the demo, the tests, CI
  and the benchmarks through FASTRTPS_DEFAULT_PROFILES_FILE (see dsposer_ros/dds.py). Do not combine
  it with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: rmw_fastrtps then adds its own transports.
  To use a real network instead, set DSPOSER_DDS_PROFILE=system (or the path of your own profile).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>dsposer_loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <!-- Discovery is unicast to the initial peers below: cover enough participant ids for a
             whole graph plus test processes (the default covers 4). -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <!-- Raw images: a 640x480 bgr8 frame is 0.9 MB in ~15 UDP fragments; with the kernel's
             default receive buffer (rmem_default, ~208 KiB) most frames overflowed it and best
             effort does not resend (2-41 % arrived). 4 MiB holds a few 1280x720 frames: 100 %
             at 640x480 and 1280x720 30 Hz (python -m dsposer_ros.ros.bench_images). Linux caps
             the request at net.core.rmem_max / wmem_max (raise them where they are smaller). -->
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="dsposer_loopback" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>dsposer_loopback_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <!-- A participant that starts (a node restarted, a standby taking over) learns of the
               running ones from their periodic announcement if it missed their first reply: with
               Fast DDS's 3 s period its first message came up to 2.9 s after its
               subscription, with 0.5 s up to 0.49 s (20 starts), at 0.19 % of a core per idle
               participant instead of 0.02 % (python -m dsposer_ros.ros.bench_discovery;
               docs/architecture.md, "Discovery"). -->
          <discovery_config>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </defaultUnicastLocatorList>
      </rtps>
    </participant>
  </profiles>
</dds>
