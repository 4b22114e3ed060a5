<?xml version="1.0" encoding="utf-8"?>
<!--
  A band-limited texture in a normally lit scene: the footprint_path integrator gives the
  camera hit its pixel footprint and then path-traces (sun + sky, one bounce of indirect light).
  A sphere (analytic) on the paper's plane, both textured with albedo-only shaders.
  More than 1 spp is needed for the lighting; the footprint then shrinks to 1/sqrt(spp)
  of a pixel per sample (mi.render scales the ray differentials) and the box film filter
  integrates the pixel.
      python -m mi_bandlimit render scenes/lit.xml -D spp=16 --out lit.png
-->
<scene version="3.0.0">
    <default name="shader" value="checker"/>
    <default name="sphere_shader" value="marble"/>
    <default name="rule" value="gaussian"/>
    <default name="width" value="480"/>
    <default name="height" value="320"/>
    <default name="spp" value="16"/>
    <default name="rfilter" value="box"/>
    <default name="jitter" value="true"/>
    <default name="max_depth" value="3"/>

    <integrator type="footprint_path">
        <integer name="max_depth" value="$max_depth"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="90"/>
        <string name="fov_axis" value="x"/>
        <float name="near_clip" value="0.1"/>
        <float name="far_clip" value="1e6"/>
        <transform name="to_world">
            <lookat origin="0, 0, 50" target="0, -100, 30" up="0, 0, 1"/>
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

    <emitter type="directional">
        <vector name="direction" x="-0.3" y="-0.6" z="-1"/>
        <rgb name="irradiance" value="2.5"/>
    </emitter>
    <emitter type="constant">
        <rgb name="radiance" value="0.35, 0.4, 0.5"/>
    </emitter>

    <shape type="ply" id="ground">
        <string name="filename" value="meshes/plane.ply"/>
        <bsdf type="diffuse">
            <texture type="bandlimited" name="reflectance">
                <string name="shader" value="$shader"/>
                <string name="rule" value="$rule"/>
                <transform name="to_uv">
                    <scale x="0.1" y="0.1"/>
                </transform>
            </texture>
        </bsdf>
    </shape>

    <shape type="sphere" id="ball">
        <point name="center" x="0" y="-90" z="25"/>
        <float name="radius" value="25"/>
        <bsdf type="diffuse">
            <texture type="bandlimited" name="reflectance">
                <string name="shader" value="$sphere_shader"/>
                <string name="rule" value="$rule"/>
                <transform name="to_uv">
                    <scale x="8" y="4"/>
                </transform>
            </texture>
        </bsdf>
    </shape>
</scene>
