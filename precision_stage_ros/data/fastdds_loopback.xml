<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS participant profile that `precision-stage benchmark` gives its node
  processes (FASTRTPS_DEFAULT_PROFILES_FILE, unless the caller has set a profile of its
  own): larger shared-memory buffers, writers that do not wake Fast DDS's event thread
  for every message, and UDP on the loopback interface only.

  Why (docs/performance.md, Process topology): the logger reads eight messages a
  sample on a CPU it shares, and falls behind in bursts, which the default shared-memory
  transport (512 KiB a segment, 512 descriptors a port) may not hold. Measured, not
  explained: interleaved here, RTF 0.136-0.286 (median 0.217) with the defaults against
  0.218-0.255 (median 0.237) with this profile, in eight rounds.

  Every writer's NACK suppression is 5 ms (Fast DDS's default: 0). After each sample
  sent, a reliable writer arms a timer per reader that, when it fires, re-marks the
  reader's in-flight changes under the writer's lock; at 0 it fires at once, every
  message, so Fast DDS's event thread woke and took the lock for each (125-153 ms of CPU
  per second of run in the stage and the controller, perf: perform_nack_supression,
  lock waits) and the next publish call waited for it. At 5 ms: 26-27 ms, the command's
  publish call's median 32-34 µs against 71-82 µs, RTF higher in 5 of 6 interleaved
  runs. What it changes: a NACK for a sample sent less than 5 ms ago is not answered
  at once (the sample is in flight), so a sample truly lost is repaired up to 5 ms
  later; reliability, history and every other QoS stay what the nodes ask for.

  Every writer's periodic heartbeat is 100 ms (Fast DDS's default: 3 s). A reader
  acknowledges what it has, and asks for what it lacks, when a heartbeat comes; so a
  run's last messages, which no later one brings a heartbeat for, were acknowledged only
  up to 3 s after they were sent, and every node's stop (which waits for its readers to
  have everything, ros/telemetry.py) waited that long, as did the repair of a message a
  busy reader's port had no room for. Measured, 2026-12-21, a 0.2 s benchmark run four
  times each, interleaved, beside a CI run: 5.0-8.2 s (mean 6.6) a run with 3 s, 4.2-5.9 s
  (mean 4.8) with 100 ms. The cost: ten heartbeats a second per writer and reader, on
  loopback, against the loop's tens of thousands of messages.

  Nothing leaves the machine: the only transports are shared memory and UDPv4 bound to
  127.0.0.1 (no built-in transports), as ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST asks.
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
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
      <nackSupressionDuration>
        <sec>0</sec>
        <nanosec>5000000</nanosec>
      </nackSupressionDuration>
    </times>
  </data_writer>
</profiles>
