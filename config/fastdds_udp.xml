<?xml version="1.0" encoding="UTF-8" ?>
<!--
  UDP only, no shared memory.  For runs whose processes share a machine but
  must talk over a network, e.g. agents in separate network namespaces
  joined by veth pairs: with shared memory Fast DDS would bypass the virtual
  network (and any packet loss injected into it).  run_network.py applies it
  with --transport udp.  Discovery stays as set by
  ROS_AUTOMATIC_DISCOVERY_RANGE (use subnet: multicast).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ftrc_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ftrc_udp_only" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ftrc_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
