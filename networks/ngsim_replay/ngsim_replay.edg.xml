<?xml version="1.0" encoding="UTF-8"?>
<!-- The limit (40 m/s) is above any NGSIM speed, so the speed-limit fail-safe never binds. -->
<edges>
    <edge id="road" from="S" to="E" numLanes="1" speed="40"/>
</edges>
