<?xml version="1.0" encoding="utf-8"?>
<!--
  An eye-level view of a textured ground: the plane z = 0 (u = world x, v = world y, the
  plane's mesh), the camera 1.7 above it looking along -y, 20 degrees below the horizon,
  60 degree horizontal field of view (42.1 vertical at 3:2), so the horizon lies one degree
  below the top edge and the rows above it see the background. Mild aliasing, growing
  towards the horizon: the common case, where the paper's plane is the hard one.

  Defaults and parameters as scenes/plane.xml: 1 spp at the pixel centre, box filter,
  footprint integrator. Ground truth / supersampling:
      -D rule=none -D rfilter=gaussian -D jitter=true -D spp=1024
  Parameters: shader, rule (none|dorn|gaussian|box|tent|mc|footprint_exact|choices.json),
  rho, samples, parallax (none|ripples|spheres), time, sigma, width, height, spp, rfilter,
  jitter, integrator.
-->
<scene version="3.0.0">
    <default name="shader" value="checkerboard"/>
    <default name="rule" value="gaussian"/>
    <default name="rho" value="zero"/>
    <default name="samples" value="8"/>
    <default name="parallax" value="none"/>
    <default name="time" value="0"/>
    <default name="sigma" value="0.5"/>
    <default name="width" value="480"/>
    <default name="height" value="320"/>
    <default name="spp" value="1"/>
    <default name="rfilter" value="box"/>
    <default name="jitter" value="false"/>
    <default name="integrator" value="footprint"/>

    <integrator type="$integrator"/>

    <sensor type="perspective">
        <float name="fov" value="60"/>
        <string name="fov_axis" value="x"/>
        <float name="near_clip" value="0.01"/>
        <float name="far_clip" value="1e6"/>
        <transform name="to_world">
            <lookat origin="0, 0, 1.7" target="0, -0.939693, 1.357980" up="0, 0, 1"/>
        </transform>
        <sampler type="stratified">
            <integer name="sample_count" value="$spp"/>
            <boolean name="jitter" value="$jitter"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="$height"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="$rfilter"/>
        </film>
    </sensor>

    <shape type="ply" id="surface">
        <string name="filename" value="meshes/plane.ply"/>
        <bsdf type="diffuse">
            <texture type="bandlimited" name="reflectance">
                <string name="shader" value="$shader"/>
                <string name="rule" value="$rule"/>
                <string name="rho" value="$rho"/>
                <integer name="samples" value="$samples"/>
                <string name="parallax" value="$parallax"/>
                <float name="time" value="$time"/>
                <float name="sigma_pixel" value="$sigma"/>
                <vector name="light" x="0.3" y="0.8" z="1"/>
            </texture>
        </bsdf>
    </shape>
</scene>
