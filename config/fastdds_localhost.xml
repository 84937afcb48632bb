<?xml version="1.0" encoding="UTF-8"?>
<!-- FastDDS profile for every process of this project (scripts/env.sh points
     FASTRTPS_DEFAULT_PROFILES_FILE here):
     - a shared-memory transport sized for large messages (640x480 images, trajectory batches of
       1000 x 553 float32 = 2.2 MB), measured ~1.7x the default transports' throughput;
     - UDPv4 restricted to the loopback interface, so no traffic ever leaves 127.0.0.1;
     - builtin transports off, so only these two are used;
     - discovery on loopback only (unicast metatraffic and initial peers 127.0.0.1, no multicast),
       which the rmw already configures under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and which
       this profile holds by itself under ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT.
     Evidence on the send socket off loopback (tests/hardening/test_network.py; rmw_fastrtps_shared_cpp of
     Jazzy, Fast DDS 2.14.5): under LOCALHOST the rmw appends its own SHM transport and a UDPv4
     transport WITHOUT an interface allowlist (maxInitialPeersRange 32) to the profile's
     transports (rmw_fastrtps_shared_cpp/src/participant.cpp, case
     RMW_AUTOMATIC_DISCOVERY_RANGE_LOCALHOST), so every process also holds an ephemeral send
     socket bound to the host's non-loopback address and one bound to 0.0.0.0, whatever this
     file says (measured with and without the builtin section below: same sockets).  Every
     receive socket stays on 127.0.0.1 (tests/hardening/test_network.py).  Under SYSTEM_DEFAULT
     the rmw adds nothing and this profile alone gives only 127.0.0.1 sockets (measured:
     127.0.0.1 on the RTPS ports and one ephemeral 127.0.0.1 send socket; discovery and a
     publish/subscribe round trip work).  Switching the range is a change of scripts/env.sh,
     tests/conftest.py and latent_campaign (graph.py, processes) and is left to them. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>lp_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
      <port_queue_capacity>1024</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>lp_udp_loopback</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="lp_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>lp_shm</transport_id>
        <transport_id>lp_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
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
