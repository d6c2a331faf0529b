<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS participant profile of every node of a graph that uses a discovery server
  (cf_common.discovery.node_environment points FASTRTPS_DEFAULT_PROFILES_FILE here).

  mutation_tries: every process's participant starts from participant id 0 and walks up
  the RTPS port numbers until it finds free ones, at most mutation_tries times (Fast DDS
  default: 100). On one host and one domain the 101st process finds none, and then no
  participant of the domain discovers any other (seen with plain rclpy processes: 99 all
  listed by a super client, 102 none; docs/PERFORMANCE.md "Scaling").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="cf_discovery_client" is_default_profile="true">
    <rtps>
      <builtin>
        <mutation_tries>1000</mutation_tries>
      </builtin>
    </rtps>
  </participant>
</profiles>
