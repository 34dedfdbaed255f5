<?xml version="1.0" encoding="UTF-8"?>
<!-- A 3-lane highway with an on-ramp: the ramp joins an acceleration lane (4 lanes for
     300 m) that ends at "drop"; ramp vehicles merge into the right lane before it ends. -->
<edges>
    <edge id="main_in" from="west" to="merge" numLanes="3" speed="30"/>
    <edge id="accel" from="merge" to="drop" numLanes="4" speed="30"/>
    <edge id="main_out" from="drop" to="east" numLanes="3" speed="30"/>
    <edge id="ramp" from="ramp_start" to="merge" numLanes="1" speed="25"/>
</edges>
