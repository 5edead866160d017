<?xml version="1.0" encoding="UTF-8" ?>
<!-- fastdds_udp_localhost.xml for one process that composes several nodes of the graph
     (quad_fntsmc.nodes.composed; quad_fntsmc.domain.dds_env picks it): the same transport,
     and the participant does not match its own readers with its own writers
     (fastdds.ignore_local_endpoints, Fast DDS >= 2.10), so a message between two nodes of
     the process is handed over by nodes/intra.py alone, never a second time by DDS; peers in
     other processes match as before. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_only</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="quad_fntsmc_udp_localhost_composed" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>udp_only</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <propertiesPolicy>
        <properties>
          <property>
            <name>fastdds.ignore_local_endpoints</name>
            <value>true</value>
          </property>
        </properties>
      </propertiesPolicy>
    </rtps>
  </participant>
</profiles>
