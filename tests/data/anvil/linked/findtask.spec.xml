<?xml version="1.0" encoding="UTF-8"?>
<annotation-spec>
  <head>
    <valuetype-def>
      <valueset name="daType">
        <value-el>instruct</value-el>
        <value-el>explain</value-el>
        <value-el>query-w</value-el>
        <value-el>reply-y</value-el>
        <value-el>acknowledge</value-el>
      </valueset>
    </valuetype-def>
  </head>
  <body>
    <group name="ELD">
      <track-spec name="beats" type="primarypoint" />
      <track-spec name="speech" type="span" ref="ELD.beats">
        <attribute name="text" valuetype="String" />
      </track-spec>
      <track-spec name="acts" type="singleton" ref="ELD.speech">
        <attribute name="da" valuetype="daType" />
        <attribute name="referent" valuetype="String" />
      </track-spec>
      <track-spec name="pointing" type="primary">
        <attribute name="target" valuetype="String" />
      </track-spec>
      <track-spec name="handling" type="primary">
        <attribute name="action" valuetype="String" />
      </track-spec>
    </group>
    <group name="HEL">
      <track-spec name="speech" type="primary">
        <attribute name="text" valuetype="String" />
      </track-spec>
      <track-spec name="acts" type="singleton" ref="HEL.speech">
        <attribute name="da" valuetype="daType" />
        <attribute name="confident" valuetype="Boolean" />
      </track-spec>
      <track-spec name="gesture" type="primary">
        <attribute name="phrase" valuetype="ValueSet">
          <value-el>deictic</value-el>
          <value-el>iconic</value-el>
        </attribute>
        <attribute name="strength" valuetype="Number" />
      </track-spec>
      <track-spec name="pointing" type="subdivision" ref="HEL.gesture">
        <attribute name="target" valuetype="String" />
      </track-spec>
      <track-spec name="handling" type="primary">
        <attribute name="action" valuetype="String" />
      </track-spec>
    </group>
    <track-spec name="task" type="primary">
      <attribute name="task" valuetype="String" />
    </track-spec>
  </body>
</annotation-spec>
