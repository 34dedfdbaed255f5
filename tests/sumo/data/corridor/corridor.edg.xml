<?xml version="1.0" encoding="UTF-8"?>
<!-- limits 27.78 / 22.22 / 25 / 27.78 m/s (100 / 80 / 90 / 100 km/h) -->
<edges>
    <edge id="in" from="w" to="a" numLanes="1" speed="27.78"/>
    <edge id="town" from="a" to="b" numLanes="1" speed="22.22"/>
    <edge id="bridge" from="b" to="c" numLanes="1" speed="25"/>
    <edge id="out" from="c" to="e" numLanes="1" speed="27.78"/>
</edges>
