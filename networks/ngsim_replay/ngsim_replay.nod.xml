<?xml version="1.0" encoding="UTF-8"?>
<!-- A straight single-lane road, long enough for any 41 s NGSIM episode. -->
<nodes>
    <node id="S" x="0" y="0" type="priority"/>
    <node id="E" x="3000" y="0" type="priority"/>
</nodes>
