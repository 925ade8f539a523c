<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile for the EHA graph on one host: UDP on the loopback interface only, no
     shared-memory transport (its port health check can hold a publisher for 333 ms when a
     reader matches: docs/nodes.md, "DDS transport"). Used with
     ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT, which leaves the transports to this file. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>eha_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="eha_localhost" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>eha_udp_loopback</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
