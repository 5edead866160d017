<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS for the quad_fntsmc graph under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: UDP on
     the loopback interface only, no shared-memory transport (quad_fntsmc.domain.dds_env points
     FASTRTPS_DEFAULT_PROFILES_FILE here and drops the range variable, because rmw_fastrtps adds
     its own shared-memory transport for LOCALHOST whatever the profile says).
     Why: after a peer process is SIGKILLed, Fast DDS 2.14's shared-memory transport blocks a
     publish to it, or a node's teardown, on that peer's port until its watchdog notices (1 s or
     more, seen up to 5 s), holding the GIL; over UDP the writer just sends. See docs/architecture.md. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_only</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="quad_fntsmc_udp_localhost" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>udp_only</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
