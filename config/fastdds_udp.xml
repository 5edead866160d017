<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS for the quad_fntsmc graph: UDP only, no shared-memory transport. Every node and
     the launcher point FASTRTPS_DEFAULT_PROFILES_FILE here unless a profiles file is named
     (quad_fntsmc.domain.dds_env; fastdds_udp_localhost.xml under ROS_AUTOMATIC_DISCOVERY_RANGE=
     LOCALHOST).
     Why: after a peer process is SIGKILLed, Fast DDS 2.14's shared-memory transport blocks a
     publish to it, or a node's teardown, on that peer's port until its watchdog notices (1 s or
     more, seen up to 5 s), holding the GIL; over UDP the writer just sends. See docs/architecture.md. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_only</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="quad_fntsmc_udp" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>udp_only</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
