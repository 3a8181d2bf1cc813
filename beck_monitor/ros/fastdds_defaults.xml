<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS's own defaults for the node (beck_monitor/ros/dds.py): a profile file that makes no
  profile the default, for FASTRTPS_DEFAULT_PROFILES_FILE when the node's profile is not
  wanted (an empty variable makes Fast DDS log an error in every process that reads it).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="beck_monitor_unused">
      <rtps/>
    </participant>
  </profiles>
</dds>
