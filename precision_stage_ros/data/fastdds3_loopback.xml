<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The profile of fastdds_loopback.xml (which says why each setting is there), for Fast DDS 3
  (ROS 2 Kilted): the same settings, with the writer's times spelled as Fast DDS 3 reads them
  (nack_supression_duration); it refuses the whole file with Fast DDS 2's spelling
  (app/pipeline.FASTDDS_PROFILES picks the file by version).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>precision_stage_shm</transport_id>
      <type>SHM</type>
      <segment_size>4194304</segment_size>
      <port_queue_capacity>4096</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>precision_stage_loopback_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="precision_stage_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>precision_stage_shm</transport_id>
        <transport_id>precision_stage_loopback_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
  <data_writer profile_name="precision_stage_writer" is_default_profile="true">
    <times>
      <heartbeat_period>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeat_period>
      <nack_supression_duration>
        <sec>0</sec>
        <nanosec>5000000</nanosec>
      </nack_supression_duration>
    </times>
  </data_writer>
</profiles>
