<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of the dimopt_ros nodes (used unless FASTRTPS_DEFAULT_PROFILES_FILE
     or FASTDDS_DEFAULT_PROFILES_FILE is set, and only with rmw_fastrtps_cpp).
     The transports are Fast DDS's own defaults (shared memory, then UDPv4) but for the
     shared-memory segment: 4 MiB instead of 512 KiB. A dynamics node answers a batch of
     the global search with a burst of about 2 MB of torque profiles; with the default
     segment the burst overflows it and the rest waits for the reliability protocol's
     repair, about 10 ms. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>dimopt_shm</transport_id>
      <type>SHM</type>
      <segment_size>4194304</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>dimopt_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="dimopt_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>dimopt_shm</transport_id>
        <transport_id>dimopt_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
