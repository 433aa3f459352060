<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS over UDP on 127.0.0.1 only, without the shared-memory transport.

  Why: with shared memory, a process killed (SIGKILL, a crash) or stopped (SIGSTOP) while it holds its
  port's inter-process lock makes every writer to it wait for the lock's timeout, up to 1 s, inside
  rclpy's publish, which holds the GIL: the whole writing process stops (docs/reliability.md, "Transport").
  The fault-injection test uses this profile; use it for a deployment that must ride through a node's crash.

  Use (both variables: with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps adds the shared-memory
  transport itself; this profile's interface list keeps discovery and data on this host):
    export FASTRTPS_DEFAULT_PROFILES_FILE=<absolute path>/share/pantograph_control/config/fastdds_udp_localhost.xml
    export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
  Nodes started with it have no shared-memory port; other processes (ros2 topic echo, a recorder) reach them
  over UDP whether they use it or not.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp_localhost</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="pantograph_udp_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>udp_localhost</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
