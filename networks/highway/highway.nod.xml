<?xml version="1.0" encoding="UTF-8"?>
<!-- Straight three-lane highway (x = chainage, m) with an on-ramp merging at B. -->
<nodes>
    <node id="A" x="0" y="0" type="priority"/>
    <node id="B" x="2000" y="0" type="priority"/>
    <node id="C" x="2250" y="0" type="priority"/>
    <node id="D" x="3000" y="0" type="priority"/>
    <node id="R" x="1600" y="-60" type="priority"/>
</nodes>
