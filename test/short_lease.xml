<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile for a process that a test SIGKILLs: it announces a 2 s lease
     (Fast DDS' default is 20 s), so its peers forget it 2 s after it dies instead
     of 20 (a killed process sends no goodbye).  Used by test/test_faults.py. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="gyro_sim_short_lease" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>2</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
