<?xml version="1.0" encoding="UTF-8"?>
<!-- Straight three-lane motorway (x = chainage, m) with an on-ramp merging at B. -->
<nodes>
    <node id="A" x="0" y="0" type="priority"/>
    <node id="B" x="3000" y="0" type="priority"/>
    <node id="C" x="3300" y="0" type="priority"/>
    <node id="D" x="4500" y="0" type="priority"/>
    <node id="R" x="2400" y="-80" type="priority"/>
</nodes>
