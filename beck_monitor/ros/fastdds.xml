<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The node's Fast DDS participant (beck_monitor/ros/dds.py, doc/node.md): Fast DDS's own
  transports, shared memory and UDPv4, with a shared-memory port of 8192 messages instead of
  512 for all of its inputs together, so that a stall of the node's process no longer fills
  the port before the node's own queues. A sender started with this profile too has 8192
  buffers in flight instead of 512. The UDPv4 transport is Fast DDS's default one;
  ROS_AUTOMATIC_DISCOVERY_RANGE still decides how far discovery reaches. The port's health
  check stays Fast DDS's 1 s (doc/node.md): a longer one would keep a longer stop's input and
  hold the senders as long on a stopped node.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>beck_monitor_shm</transport_id>
        <type>SHM</type>
        <port_queue_capacity>8192</port_queue_capacity>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>beck_monitor_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="beck_monitor" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>beck_monitor_shm</transport_id>
          <transport_id>beck_monitor_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
