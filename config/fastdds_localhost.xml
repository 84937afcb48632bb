<?xml version="1.0" encoding="UTF-8"?>
<!-- FastDDS profile for every process of this project (scripts/env.sh points
     FASTRTPS_DEFAULT_PROFILES_FILE here):
     - a shared-memory transport sized for large messages (640x480 images, trajectory batches of
       1000 x 553 float32 = 2.2 MB), measured ~1.7x the default transports' throughput;
     - UDPv4 restricted to the loopback interface, so no traffic ever leaves 127.0.0.1;
     - builtin transports off, so only these two are used. -->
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
    </rtps>
  </participant>
</profiles>
