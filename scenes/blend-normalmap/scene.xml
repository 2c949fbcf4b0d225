<!-- blend-normalmap: a sphere of blendbsdf (rough gold and blue diffuse, blended by a
     checkerboard weight) on a normal-mapped rough-plastic floor (an egg-crate normal map), lit
     by a small area light and a dim sky. Small (128 x 128): the reference-image test of
     Mitsuba 3's blendbsdf and normalmap. Ours, CC0 (see SOURCE.md). -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="resx" value="128"/>
    <default name="resy" value="128"/>

    <integrator type="path">
        <integer name="max_depth" value="6"/>
        <integer name="rr_depth" value="5"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="45"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="0, 3.2, 5.2" target="0, 0.5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$resx"/>
            <integer name="height" value="$resy"/>
            <rfilter type="box"/>
            <string name="pixel_format" value="rgb"/>
        </film>
    </sensor>

    <bsdf type="blendbsdf" id="blend">
        <texture type="checkerboard" name="weight">
            <float name="color0" value="0.15"/>
            <float name="color1" value="0.85"/>
            <transform name="to_uv"><scale x="8" y="4"/></transform>
        </texture>
        <bsdf type="roughconductor">
            <string name="distribution" value="ggx"/>
            <string name="material" value="Au"/>
            <float name="alpha" value="0.12"/>
        </bsdf>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.2, 0.35, 0.6"/>
        </bsdf>
    </bsdf>

    <bsdf type="normalmap" id="floor">
        <texture type="bitmap" name="normalmap">
            <string name="filename" value="textures/normalmap.png"/>
            <boolean name="raw" value="true"/>
        </texture>
        <bsdf type="roughplastic">
            <string name="distribution" value="ggx"/>
            <float name="alpha" value="0.15"/>
            <rgb name="diffuse_reflectance" value="0.5, 0.45, 0.4"/>
        </bsdf>
    </bsdf>

    <!-- the floor: 8 x 8 at y = 0 -->
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/><scale value="4"/></transform>
        <ref id="floor"/>
    </shape>

    <shape type="sphere">
        <point name="center" x="0" y="1" z="0"/>
        <float name="radius" value="1"/>
        <ref id="blend"/>
    </shape>

    <!-- a small light above, behind and to the left of the sphere -->
    <shape type="rectangle">
        <transform name="to_world">
            <scale x="0.4" y="0.4"/>
            <lookat origin="-2.0, 4.5, -2.0" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="150, 140, 125"/>
        </emitter>
    </shape>

    <emitter type="constant">
        <rgb name="radiance" value="0.15, 0.17, 0.2"/>
    </emitter>
</scene>
