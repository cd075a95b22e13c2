<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS transports of every node the bring-up starts (FASTRTPS_DEFAULT_PROFILES_FILE; the
     runner sets it unless it is set already; ignored by other RMWs).

     Why: Fast DDS's built-in shared-memory transport has 512 KiB segments, so a 640 x 480 rgb8
     image_raw (900 KiB) falls back to UDP fragments, which a busy host's 208 KiB socket buffers
     drop: on the emulated graph the estimator saw 4.2 of the renderer's 30 frames a second, with
     gaps of 2.6 s that aborted episodes (inputs older than max_input_age_s). With 4 MiB segments
     it sees about 25 a second, the longest gap 0.2 s. UDP stays for other hosts. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>shm_images</transport_id>
      <type>SHM</type>
      <segment_size>4194304</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="tentamorph_node" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>shm_images</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
